# The Performance issue's GPU measurements; results under $OUT. Name the parts to run, one call each
# at most 10 minutes: `bash performance.sh selection` (~1 min), `... pipeline` (~6 min),
# `... replications` (~9 min: MJX compilation on the GPU took over 70 s per case on an H100).
parts=${*:?name the parts to run: selection, pipeline, replications}
source benchmarks/gpu/prelude.sh
for part in $parts; do
  date
  case $part in
    selection)
      timeout 45 python3 benchmarks/selection.py --split --steps 100 --out $OUT/selection_gpu.json 2>&1 | tail -14 | tee $OUT/selection.txt ;;
    pipeline)
      timeout 330 python3 benchmarks/pipeline.py --config experiments/configs/table1.yaml --budget 10000 --progress-every 500 --out $OUT/pipeline_gpu.json 2>&1 | grep -v -i "warning\|warp" | tee $OUT/pipeline.txt | tail -40 ;;
    replications)
      timeout 540 python3 benchmarks/replications.py --seeds 1 10 --no-sequential --evaluations 10 --timeout 250 --out $OUT/replications_gpu.json 2>&1 | grep -v -i "warning\|warp" | tail -8 | tee $OUT/replications.txt ;;
    *) echo "unknown part $part (selection, pipeline, replications)"; exit 2 ;;
  esac
done
date
