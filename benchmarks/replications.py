"""Replications as a batch axis: wall time of E evaluations for S seeds stepped together.

Each case is one process running :class:`~rfqd_jax.algorithms.runner.Runner` (RF-QD, MJX
world, small model) for S seeds: a warm-up that compiles every path (random init, first
training, refill, selection, retraining, a reset), then E timed evaluations (each one real
behaviour per seed, retrains and refills included). The table gives the ratio
time(S) / time(1): S for a machine that gains nothing from batching, near 1 where the batch
is free. Every case runs in its own subprocess with a timeout.

    python benchmarks/replications.py --out benchmarks/results/replications_cpu.json
    python benchmarks/replications.py --evaluations 40 --out benchmarks/results/replications_gpu.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from harness import SMALL_RF_QD, run_case, write_results

OVERRIDES = ["world.backend=mjx", *SMALL_RF_QD]
"""The benchmark's config: the MJX world, a small model, short refills, frequent retrains."""


def _totals(runner: object) -> tuple[int, int]:
    """Retrainings and refills (summed over seeds) so far of a ``Runner``."""
    counters = runner.state.counters
    return int(counters.retrains[0]), int(counters.refills.sum())


def _run_case(case: str, num_seeds: int, warmup: int, evaluations: int) -> dict:
    import jax
    import numpy as np

    from rfqd_jax.algorithms.runner import Runner
    from rfqd_jax.config import load_config

    config = load_config(overrides=OVERRIDES)
    start = time.perf_counter()
    runner = Runner(config, list(range(num_seeds)))
    runner.world.reset(np.zeros(num_seeds, bool))  # compiles the per-seed reset
    for _ in range(warmup):
        runner.step()
    warmup_s = time.perf_counter() - start
    retrains, refills = _totals(runner)
    start = time.perf_counter()
    for _ in range(evaluations):
        runner.step()
    seconds = time.perf_counter() - start
    return {
        "case": case,
        "seeds": num_seeds,
        "evaluations": evaluations,
        "seconds": seconds,
        "ms_per_evaluation": 1e3 * seconds / evaluations,
        "retrains": _totals(runner)[0] - retrains,
        "refills": _totals(runner)[1] - refills,
        "warmup_s": warmup_s,
        "device": str(jax.devices()[0]),
    }


def _subprocess(case: str, seeds: int, args: argparse.Namespace) -> dict:
    cmd = [
        sys.executable, __file__, "--case", case, "--num-seeds", str(seeds),
        "--warmup", str(args.warmup), "--evaluations", str(args.evaluations),
    ]
    return run_case(cmd, args.timeout, {"case": case, "seeds": seeds})

def _print_table(rows: list[dict]) -> None:
    base = next((r["seconds"] for r in rows if r["case"] == "batched" and r["seeds"] == 1 and "error" not in r), None)
    header = ("case", "seeds", "ms/evaluation", "time(S)/time(1)", "retrains", "refills", "warm-up s")
    print(f"{header[0]:<11} " + " ".join(f"{h:>{w}}" for h, w in zip(header[1:], (5, 14, 16, 9, 8, 10))))
    for r in rows:
        if "error" in r:
            print(f"{r['case']:<11} {r['seeds']:>5} failed: {r['error'][-80:]}")
            continue
        ratio = f"{r['seconds'] / base:.2f}" if base else "-"
        print(
            f"{r['case']:<11} {r['seeds']:>5} {r['ms_per_evaluation']:>14.1f} {ratio:>16} "
            f"{r['retrains']:>9} {r['refills']:>8} {r['warmup_s']:>10.1f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 4, 10], help="numbers of seeds S")
    parser.add_argument("--evaluations", type=int, default=10, help="timed evaluations E")
    parser.add_argument("--warmup", type=int, default=10, help="evaluations before timing (compiles every path)")
    parser.add_argument("--timeout", type=float, default=1200.0, help="seconds per case")
    parser.add_argument("--out", default=None, help="JSON output path")
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--num-seeds", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        print(json.dumps(_run_case(args.case, args.num_seeds, args.warmup, args.evaluations)))
        return
    cases = [("batched", s) for s in args.seeds]
    rows = []
    for case, seeds in cases:
        rows.append(_subprocess(case, seeds, args))
        print(json.dumps(rows[-1]), flush=True)
    _print_table(rows)
    if args.out:
        write_results(args.out, rows, overrides=OVERRIDES, warmup=args.warmup)

if __name__ == "__main__":
    main()
