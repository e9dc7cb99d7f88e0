# The Performance issue's GPU measurements in one ~9.5 min call; results under $OUT.
source benchmarks/gpu/prelude.sh
date
timeout 45 python3 benchmarks/selection.py --split --steps 100 --out $OUT/selection_gpu.json 2>&1 | tail -14 | tee $OUT/selection.txt
date
timeout 330 python3 benchmarks/pipeline.py --config experiments/configs/table1.yaml --budget 10000 --progress-every 500 --out $OUT/pipeline_gpu.json 2>&1 | grep -v -i "warning\|warp" | tee $OUT/pipeline.txt | tail -40
date
timeout 150 python3 benchmarks/replications.py --seeds 1 10 --no-sequential --evaluations 10 --timeout 70 --out $OUT/replications_gpu.json 2>&1 | grep -v -i "warning\|warp" | tail -8 | tee $OUT/replications.txt
date
