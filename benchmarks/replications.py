"""S seeds in one process: wall time of E evaluations of a :class:`~rfqd_jax.algorithms.runner.Runner` of S seeds.

Each case is one process running the runner (by default RF-QD on the MJX world with a small
model; ``--config`` and KEY=VALUE overrides choose another, e.g. Table 1's on the C world) for
S seeds: a warm-up that compiles every path (random init, first training, refill, selection,
retraining, a reset), then E timed evaluations (each one real behaviour per seed, retrains and
refills included). The same process also times the floor: one behaviour's bare physics
(``harness.bare_physics_seconds``). The table gives time(S) / time(1) (S for a machine that
gains nothing from the seed axis, near 1 where it is free), evaluations per second summed over
the seeds, the physics-bound rate S / floor and the share of it reached, and time(1) / floor.
Every case runs in its own subprocess with a timeout.

    python benchmarks/replications.py --out benchmarks/results/replications_cpu.json
    python benchmarks/replications.py --seeds 1 2 --backend mujoco --out benchmarks/results/seeds_cpu.json
    python benchmarks/replications.py --config experiments/configs/table1.yaml --backend mujoco --seeds 1 16 \
        --warmup 600 --evaluations 1000 --out benchmarks/results/seeds_gpu_table1.json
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
    import jax

    counters = jax.device_get(runner.state.counters)
    return int(counters.retrains[0]), int(counters.refills.sum())


def _overrides(args: argparse.Namespace) -> list[str]:
    """The cases' settings: the small RF-QD config (no ``--config``) or the file's, then ``--backend`` and KEY=VALUE."""
    base = OVERRIDES if args.config is None else []
    return base + ([f"world.backend={args.backend}"] if args.backend else []) + list(args.overrides)


def _run_case(case: str, num_seeds: int, warmup: int, evaluations: int, config_path: str | None, overrides: list[str]) -> dict:
    import jax
    import numpy as np
    from harness import bare_physics_seconds

    from rfqd_jax.algorithms.runner import Runner
    from rfqd_jax.config import load_config

    config = load_config(config_path, overrides + [f"loop.budget={warmup + evaluations}"])
    floor = bare_physics_seconds(config)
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
        "backend": config.world.backend,
        "evaluations": evaluations,
        "seconds": seconds,
        "ms_per_evaluation": 1e3 * seconds / evaluations,
        "evaluations_per_s": num_seeds * evaluations / seconds,
        "floor_ms": 1e3 * floor,
        "physics_bound_per_s": num_seeds / floor,
        "retrains": _totals(runner)[0] - retrains,
        "refills": _totals(runner)[1] - refills,
        "warmup_s": warmup_s,
        "device": str(jax.devices()[0]),
    }


def _subprocess(case: str, seeds: int, args: argparse.Namespace) -> dict:
    cmd = [
        sys.executable, __file__, "--case", case, "--num-seeds", str(seeds),
        "--warmup", str(args.warmup), "--evaluations", str(args.evaluations),
        *(["--config", args.config] if args.config else []), *(["--backend", args.backend] if args.backend else []),
        *args.overrides,
    ]
    return run_case(cmd, args.timeout, {"case": case, "seeds": seeds})

def _print_table(rows: list[dict]) -> None:
    base = next((r["seconds"] for r in rows if r["case"] == "batched" and r["seeds"] == 1 and "error" not in r), None)
    header = ("seeds", "ms/step", "time(S)/time(1)", "evals/s", "floor ms", "S/floor /s", "share", "step/floor", "retrains", "refills", "warm-up s")
    widths = (5, 9, 16, 9, 9, 11, 6, 11, 9, 8, 10)
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, widths)))
    for r in rows:
        if "error" in r:
            print(f"{r['seeds']:>5} failed: {r['error'][-80:]}")
            continue
        ratio = f"{r['seconds'] / base:.2f}" if base else "-"
        values = (
            r["seeds"], f"{r['ms_per_evaluation']:.1f}", ratio, f"{r['evaluations_per_s']:.1f}", f"{r['floor_ms']:.1f}",
            f"{r['physics_bound_per_s']:.1f}", f"{r['evaluations_per_s'] / r['physics_bound_per_s']:.2f}",
            f"{r['ms_per_evaluation'] / r['floor_ms']:.2f}", r["retrains"], r["refills"], f"{r['warmup_s']:.1f}",
        )
        print(" ".join(f"{v:>{w}}" for v, w in zip(values, widths)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 4, 10], help="numbers of seeds S")
    parser.add_argument("--evaluations", type=int, default=10, help="timed evaluations E")
    parser.add_argument("--warmup", type=int, default=10, help="evaluations before timing (compiles every path)")
    parser.add_argument("--timeout", type=float, default=1200.0, help="seconds per case")
    parser.add_argument("--config", default=None, help="YAML config of the runs (default: a small RF-QD on MJX)")
    parser.add_argument("--backend", default=None, choices=("mujoco", "mjx"), help="world.backend of the runs")
    parser.add_argument("overrides", nargs="*", help="KEY=VALUE settings of the runs")
    parser.add_argument("--out", default=None, help="JSON output path")
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--num-seeds", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        print(json.dumps(_run_case(args.case, args.num_seeds, args.warmup, args.evaluations, args.config, _overrides(args))))
        return
    cases = [("batched", s) for s in args.seeds]
    rows = []
    for case, seeds in cases:
        rows.append(_subprocess(case, seeds, args))
        print(json.dumps(rows[-1]), flush=True)
    _print_table(rows)
    if args.out:
        write_results(args.out, rows, config=args.config, overrides=_overrides(args), warmup=args.warmup)

if __name__ == "__main__":
    main()
