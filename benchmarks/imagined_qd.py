"""QD in imagination: imagined generations per second of the whole loop, per emitter.

One generation = the emitter's batch (Iso+LineDD offspring of B elites, or E x lambda CMA-ME
samples), the ensemble's prediction of it (``imagine()``), the insertion into the imagined
archive and the emitter's update, all inside :func:`~rfqd_jax.algorithms.imagined_qd.imagined_repertoire`'s
``lax.while_loop``. ``imagination.num_added`` is never reached, so every call runs
``--generations`` generations. The real archive holds 200 random genotypes scored by a
randomly initialised ensemble (speed does not depend on training). Each emitter is compiled
ahead of time; the emitters take turns in ``--reps`` timed calls and the fastest call of each
is kept, so that load from other processes hits them alike.

    python benchmarks/imagined_qd.py --out benchmarks/results/imagined_qd_cpu.json
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import os
import sys
import time

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_cpu_enable_concurrency_optimized_scheduler=false"
).strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from harness import write_results  # noqa: E402

from rfqd_jax.algorithms.imagined_qd import ImaginationSetup, imagined_repertoire, predict  # noqa: E402
from rfqd_jax.config import load_config  # noqa: E402
from rfqd_jax.algorithms.qd_params import empty_repertoire  # noqa: E402
from rfqd_jax.model.model_state import init_model_state  # noqa: E402
from rfqd_jax.qd.repertoire import add  # noqa: E402

EMITTERS = ("iso_line_dd", "cma_max_disagreement", "cma_min_disagreement", "cma_random_direction")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hidden", type=int, default=64, help="width of the two hidden layers")
    parser.add_argument("--model-step", type=int, default=10, help="model step n")
    parser.add_argument("--batch", type=int, default=200, help="Iso+LineDD offspring per generation")
    parser.add_argument("--cma-emitters", type=int, default=4, help="CMA-ME emitters (x 50 samples)")
    parser.add_argument("--generations", type=int, default=20, help="generations per call")
    parser.add_argument("--reps", type=int, default=5, help="timed calls per emitter (the fastest is kept)")
    parser.add_argument("--out", type=str, default=None, help="write the results as JSON here")
    args = parser.parse_args()
    overrides = [
        f"model.hidden_sizes=[{args.hidden}, {args.hidden}]",
        f"model.model_step={args.model_step}",
        f"imagination.batch_size={args.batch}",
        f"imagination.cma_emitters={args.cma_emitters}",
        "imagination.num_added=1000000",
        f"imagination.max_generations={args.generations}",
    ]
    config = load_config(overrides=overrides)
    model_state = init_model_state(jax.random.key(0), config.model)
    start = jnp.zeros(46).at[0].set(0.13).at[3].set(1.0)
    extras = {"disagreement": jnp.zeros(()), "local_end_pose": jnp.zeros((3,))}
    real = empty_repertoire(replace(config, seed=0), extras)
    genotypes = jax.random.uniform(jax.random.key(1), (200, 36))
    setups = {e: ImaginationSetup.from_config(load_config(overrides=[*overrides, f"imagination.emitter={e}"])) for e in EMITTERS}
    pred = predict(model_state, genotypes, start, setups["iso_line_dd"])
    real, _ = add(real, genotypes, pred.descriptor, pred.fitness, {"disagreement": pred.disagreement, "local_end_pose": pred.final_pose}, pred.valid)
    key = jax.random.key(2)
    calls, compile_s = {}, {}
    for emitter, setup in setups.items():
        begin = time.perf_counter()
        compiled = imagined_repertoire.lower(key, real, model_state, start, setup).compile()
        compile_s[emitter] = time.perf_counter() - begin
        calls[emitter] = (lambda c=compiled: c(key, real, model_state, start))
    times = {e: [] for e in EMITTERS}
    generations = {}
    for _ in range(args.reps):
        for emitter, call in calls.items():
            begin = time.perf_counter()
            out = jax.block_until_ready(call())
            times[emitter].append(time.perf_counter() - begin)
            generations[emitter] = int(out[2])
    rows = []
    print(f"{'emitter':>22} {'batch':>6} {'gens':>5} {'best s':>8} {'gen/s':>8} {'compile s':>9}")
    for emitter in EMITTERS:
        batch = args.batch if emitter == "iso_line_dd" else 50 * args.cma_emitters
        best = min(times[emitter])
        row = {
            "emitter": emitter, "batch": batch, "generations": generations[emitter], "best_s": best,
            "generations_per_s": generations[emitter] / best, "compile_s": compile_s[emitter], "times_s": times[emitter],
        }
        rows.append(row)
        print(f"{emitter:>22} {batch:>6} {row['generations']:>5} {best:>8.4f} {row['generations_per_s']:>8.2f} {compile_s[emitter]:>9.1f}")
    if args.out:
        write_results(args.out, rows, settings=vars(args), load_average_1m=os.getloadavg()[0])
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
