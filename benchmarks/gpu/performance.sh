# The Performance issue's GPU measurements; results under $OUT. `bash performance.sh` runs all three
# (~9.5 min, one call); `bash performance.sh selection replications` or `... pipeline` runs a part, so
# that a machine taken back mid-call loses less.
source benchmarks/gpu/prelude.sh
parts=${@:-selection pipeline replications}
for part in $parts; do
  date
  case $part in
    selection)
      timeout 45 python3 benchmarks/selection.py --split --steps 100 --out $OUT/selection_gpu.json 2>&1 | tail -14 | tee $OUT/selection.txt ;;
    pipeline)
      timeout 330 python3 benchmarks/pipeline.py --config experiments/configs/table1.yaml --budget 10000 --progress-every 500 --out $OUT/pipeline_gpu.json 2>&1 | grep -v -i "warning\|warp" | tee $OUT/pipeline.txt | tail -40 ;;
    replications)
      timeout 150 python3 benchmarks/replications.py --seeds 1 10 --no-sequential --evaluations 10 --timeout 70 --out $OUT/replications_gpu.json 2>&1 | grep -v -i "warning\|warp" | tail -8 | tee $OUT/replications.txt ;;
    *) echo "unknown part $part (selection, pipeline, replications)"; exit 2 ;;
  esac
done
date
