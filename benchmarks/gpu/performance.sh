# The GPU measurements of benchmarks/README.md; results under $OUT. Name the parts to run; each takes
# at most 10 minutes: `bash performance.sh selection` (~1 min), `... pipeline` (~7 min),
# `... replications` (~9 min: MJX compilation on the GPU took over 70 s per case on an H100),
# `... novelty` (~1 min: the block top-k against all cells), `... model_step` (~5 min: accuracy of
# the [500, 500] model imagined at TF32 and full float32), `... seeds` (~9 min: Table 1's config on the C world,
# 1 and 16 seeds in one process, beside the bare physics of one behaviour).
parts=${*:?name the parts to run: selection, novelty, pipeline, replications, model_step, seeds}
source benchmarks/gpu/prelude.sh
for part in $parts; do
  date
  case $part in
    selection)
      timeout 75 python3 benchmarks/selection.py --split --floor --steps 100 --out $OUT/selection_gpu.json 2>&1 | tail -24 | tee $OUT/selection.txt ;;
    novelty)
      timeout 90 python3 benchmarks/novelty.py --out $OUT/novelty_gpu.json 2>&1 | tail -12 | tee $OUT/novelty.txt ;;
    model_step)
      timeout 420 python3 benchmarks/model_step.py --hidden 500 500 --steps 2 5 10 --precisions default highest --out $OUT/model_step_gpu.json 2>&1 | grep -v -i "warning" | tail -12 | tee $OUT/model_step.txt ;;
    pipeline)
      timeout 480 python3 benchmarks/pipeline.py --config experiments/configs/table1.yaml --budget 10000 --progress-every 500 --out $OUT/pipeline_gpu.json 2>&1 | grep -v -i "warning\|warp" | tee $OUT/pipeline.txt | tail -40 ;;
    replications)
      timeout 540 python3 benchmarks/replications.py --seeds 1 10 --evaluations 10 --timeout 250 --out $OUT/replications_gpu.json 2>&1 | grep -v -i "warning\|warp" | tail -8 | tee $OUT/replications.txt ;;
    seeds)
      timeout 570 python3 benchmarks/replications.py --config experiments/configs/table1.yaml --backend mujoco --seeds 1 16 --warmup 600 --evaluations 600 --timeout 280 --out $OUT/seeds_gpu_table1.json 2>&1 | grep -v -i "warning\|warp" | tail -8 | tee $OUT/seeds.txt ;;
    *) echo "unknown part $part (selection, novelty, pipeline, replications, model_step, seeds)"; exit 2 ;;
  esac
done
date
