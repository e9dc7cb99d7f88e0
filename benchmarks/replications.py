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

Seeds refill and retrain at their own cadence, so seed 0 alone may do less model work than the
seeds of a batch. ``--each-seed-alone`` also runs every seed 0..S-1 of the largest S alone and
sets the batch beside the slowest of them and their mean (the batch does every seed's work).
``--phases`` times the step's parts in every case (each blocks until its result is ready, so
the total is a little above an unprofiled step's): the world, the jitted plan / choose / record,
the refills by imagination and the retrainings, ms per evaluation.
``--host-devices N`` splits the CPU into N XLA devices (``--xla_force_host_platform_device_count``)
and runs each batch whose S is a multiple of N with ``parallel.devices=N``: each device trains
and imagines for its share of the seeds on its own thread (refills that fall on different
evaluations for different seeds still run one after another).

    python benchmarks/replications.py --out benchmarks/results/replications_cpu.json
    python benchmarks/replications.py --seeds 1 2 --backend mujoco --out benchmarks/results/seeds_cpu.json
    python benchmarks/replications.py --seeds 1 2 --backend mujoco --each-seed-alone --host-devices 2
    python benchmarks/replications.py --config experiments/configs/table1.yaml --backend mujoco --seeds 1 16 \
        --warmup 600 --evaluations 1000 --out benchmarks/results/seeds_gpu_table1.json
"""

from __future__ import annotations

import argparse
import json
import os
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


def _timed_phases(runner: object) -> dict[str, float]:
    """Wrap the runner's parts in timers that block on their results; returns the seconds per part, filled as it runs."""
    import jax

    import rfqd_jax.algorithms.runner as runner_module

    seconds: dict[str, float] = {}

    def timed(name: str, fn: object, block: object = None) -> object:
        def wrapped(*args: object, **kwargs: object) -> object:
            start = time.perf_counter()
            out = fn(*args, **kwargs)
            jax.block_until_ready(out if block is None else block())
            seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - start
            return out

        return wrapped

    runner._refill = timed("refill", runner._refill, lambda: runner.state)
    runner._retrain = timed("retrain", runner._retrain, lambda: runner.state)
    runner.world.execute = timed("world", runner.world.execute)
    for name in ("seed_plan", "seed_choose", "seed_record"):
        setattr(runner_module, name, timed(name.removeprefix("seed_"), getattr(runner_module, name)))
    return seconds


def _run_case(
    case: str, seeds: list[int], warmup: int, evaluations: int, config_path: str | None, overrides: list[str],
    phases: bool = False,
) -> dict:
    import jax
    import numpy as np
    from harness import bare_physics_seconds

    from rfqd_jax.algorithms.runner import Runner
    from rfqd_jax.config import load_config

    num_seeds = len(seeds)
    config = load_config(config_path, overrides + [f"loop.budget={warmup + evaluations}"])
    floor = bare_physics_seconds(config)
    start = time.perf_counter()
    runner = Runner(config, seeds)
    runner.world.reset(np.zeros(num_seeds, bool))  # compiles the per-seed reset
    for _ in range(warmup):
        runner.step()
    warmup_s = time.perf_counter() - start
    retrains, refills = _totals(runner)
    parts = _timed_phases(runner) if phases else {}
    start = time.perf_counter()
    for _ in range(evaluations):
        runner.step()
    seconds = time.perf_counter() - start
    return {
        **({"phases_ms_per_evaluation": {k: 1e3 * v / evaluations for k, v in parts.items()}} if phases else {}),
        "case": case,
        "seeds": num_seeds,
        "seed_list": seeds,
        "devices": config.parallel.devices,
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


def _subprocess(case: str, seeds: list[int], args: argparse.Namespace) -> dict:
    devices = args.host_devices if case == "batched" and len(seeds) > 1 and len(seeds) % args.host_devices == 0 else 1
    cmd = [
        sys.executable, __file__, "--case", case, "--seed-list", ",".join(map(str, seeds)),
        "--warmup", str(args.warmup), "--evaluations", str(args.evaluations),
        *(["--config", args.config] if args.config else []), *(["--backend", args.backend] if args.backend else []),
        *(["--phases"] if args.phases else []), *args.overrides, f"parallel.devices={devices}",
    ]
    env = None
    if args.host_devices > 1:
        flag = f"--xla_force_host_platform_device_count={args.host_devices}"
        env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()}
    return run_case(cmd, args.timeout, {"case": case, "seeds": len(seeds)}, env)


def _label(row: dict) -> int | str:
    """A table row's first cell: S for a batch, ``seed s`` for a seed run alone."""
    return row["seeds"] if row["case"] == "batched" else f"seed {row['seed_list'][0]}"


def _print_alone(rows: list[dict]) -> None:
    """The largest batch against its seeds run alone (``--each-seed-alone``)."""
    alone = [r for r in rows if r["case"] == "alone" and "error" not in r]
    batches = [r for r in rows if r["case"] == "batched" and "error" not in r and r["seeds"] > 1]
    if not alone or not batches:
        return
    batch = max(batches, key=lambda r: r["seeds"])
    slowest, mean = max(r["seconds"] for r in alone), sum(r["seconds"] for r in alone) / len(alone)
    print(
        f"{batch['seeds']} seeds in one process: {batch['seconds'] / slowest:.2f}x the slowest of them alone, "
        f"{batch['seconds'] / mean:.2f}x their mean (alone, ms/step: "
        + ", ".join(f"seed {r['seed_list'][0]} {r['ms_per_evaluation']:.1f}" for r in alone) + ")"
    )


def _print_phases(rows: list[dict]) -> None:
    """ms per evaluation of each part of the step, per case (``--phases``)."""
    names = ("world", "plan", "choose", "record", "refill", "retrain")
    print(" ".join(f"{h:>10}" for h in ("seeds", "devices", *names, "rest")))
    for r in rows:
        if "phases_ms_per_evaluation" not in r:
            continue
        parts = r["phases_ms_per_evaluation"]
        rest = r["ms_per_evaluation"] - sum(parts.values())
        print(" ".join(f"{v:>10}" for v in (_label(r), r["devices"], *(f"{parts.get(n, 0.0):.2f}" for n in names), f"{rest:.2f}")))


def _print_table(rows: list[dict]) -> None:
    base = next((r["seconds"] for r in rows if r["case"] == "batched" and r["seeds"] == 1 and "error" not in r), None)
    header = ("seeds", "devices", "ms/step", "time(S)/time(1)", "evals/s", "floor ms", "S/floor /s", "share", "step/floor", "retrains", "refills", "warm-up s")
    widths = (10, 7, 9, 16, 9, 9, 11, 6, 11, 9, 8, 10)
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, widths)))
    for r in rows:
        if "error" in r:
            print(f"{r['seeds']:>10} failed: {r['error'][-80:]}")
            continue
        ratio = f"{r['seconds'] / base:.2f}" if base else "-"
        values = (
            _label(r), r["devices"], f"{r['ms_per_evaluation']:.1f}", ratio, f"{r['evaluations_per_s']:.1f}", f"{r['floor_ms']:.1f}",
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
    parser.add_argument("--seed-list", default="0", help=argparse.SUPPRESS)
    parser.add_argument(
        "--each-seed-alone", action="store_true", help="also run each seed of the largest S alone (its own cadence of refills)"
    )
    parser.add_argument("--phases", action="store_true", help="time the step's parts too (each blocking on its result)")
    parser.add_argument("--host-devices", type=int, default=1, help="XLA CPU devices; batches of a multiple of it split over them")
    args = parser.parse_args()
    if args.case:
        seeds = [int(s) for s in args.seed_list.split(",")]
        print(json.dumps(_run_case(args.case, seeds, args.warmup, args.evaluations, args.config, _overrides(args), args.phases)))
        return
    cases = [("batched", list(range(s))) for s in args.seeds]
    if args.each_seed_alone:
        cases += [("alone", [s]) for s in range(1, max(args.seeds))]  # seed 0 alone is the S = 1 batch
    rows = []
    for case, seeds in cases:
        rows.append(_subprocess(case, seeds, args))
        print(json.dumps(rows[-1]), flush=True)
    _print_table(rows)
    if args.phases:
        _print_phases(rows)
    if args.each_seed_alone:
        _print_alone([{**r, "case": "alone"} if r["case"] == "batched" and r["seeds"] == 1 else r for r in rows])
    if args.out:
        write_results(
            args.out, rows, config=args.config, overrides=_overrides(args), warmup=args.warmup, host_devices=args.host_devices
        )

if __name__ == "__main__":
    main()
