"""Scaling over devices: imagined generations/s and batched-replication evaluations/s on D devices.

``imagine`` cases: one :func:`~rfqd_jax.model.imagination.imagine` call (a generation) over a
candidate batch of B split over D devices (:func:`rfqd_jax.sharding.shard_leading`), the
model replicated; the fastest of ``--reps`` calls. ``replications`` cases:
:class:`~rfqd_jax.algorithms.runner.Runner` (RF-QD, small model) for S seeds
with ``parallel.devices=D``, a warm-up that compiles every path, then E timed evaluations
per seed; evaluations/s counts all seeds. Each case runs in its own subprocess with a
timeout: on a CPU with D fake devices (``--xla_force_host_platform_device_count=D``, which
share the same cores: the table shows correctness and overhead, not speed-up), on GPUs with
D of the real devices (counts above ``jax.device_count()`` are skipped).

    python benchmarks/scaling.py --out benchmarks/results/scaling_cpu.json
    python benchmarks/scaling.py --batch 4096 --seeds 8 --backend mjx --evaluations 20 --out benchmarks/results/scaling_gpu.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from harness import SMALL_RF_QD, run_case, write_results

OVERRIDES = SMALL_RF_QD
"""The replication cases' config (that of ``benchmarks/replications.py``, the backend set by ``--backend``)."""


def _imagine_case(devices: int, batch: int, hidden: int, model_step: int, reps: int) -> dict:
    import jax
    import jax.numpy as jnp

    from rfqd_jax.config import ControllerConfig, ModelConfig
    from rfqd_jax.model.imagination import imagine
    from rfqd_jax.model.model_state import init_model_state
    from rfqd_jax.sharding import make_mesh, replicate, shard_leading
    from rfqd_jax.state import STATE_DIM

    config = ModelConfig(hidden_sizes=(hidden, hidden), model_step=model_step)
    mesh = make_mesh(devices)
    state = replicate(init_model_state(jax.random.key(0), config), mesh)
    params = shard_leading(jax.random.uniform(jax.random.key(1), (batch, 36)), mesh)
    start = replicate(jnp.zeros(STATE_DIM).at[0].set(0.13).at[3].set(1.0), mesh)

    def generation() -> jax.Array:
        return imagine(state, params, start, config, ControllerConfig(), 0.01, 300).final_pose

    begin = time.perf_counter()
    jax.block_until_ready(generation())
    compile_s = time.perf_counter() - begin
    times = []
    for _ in range(reps):
        begin = time.perf_counter()
        jax.block_until_ready(generation())
        times.append(time.perf_counter() - begin)
    return {
        "case": "imagine", "devices": devices, "batch": batch, "hidden": [hidden, hidden], "model_step": model_step,
        "seconds": min(times), "generations_per_s": 1.0 / min(times), "compile_s": compile_s,
        "shards": len(generation().addressable_shards), "device": str(jax.devices()[0]),
    }


def _replications_case(devices: int, seeds: int, backend: str, warmup: int, evaluations: int) -> dict:
    import jax

    from rfqd_jax.algorithms.runner import Runner
    from rfqd_jax.config import load_config

    config = load_config(overrides=OVERRIDES + [f"world.backend={backend}", f"parallel.devices={devices}"])
    begin = time.perf_counter()
    runner = Runner(config, list(range(seeds)))
    for _ in range(warmup):
        runner.step()
    warmup_s = time.perf_counter() - begin
    begin = time.perf_counter()
    for _ in range(evaluations):
        runner.step()
    seconds = time.perf_counter() - begin
    return {
        "case": "replications", "devices": devices, "seeds": seeds, "backend": backend, "evaluations": evaluations,
        "seconds": seconds, "evaluations_per_s": seeds * evaluations / seconds, "warmup_s": warmup_s,
        "retrains": int(runner.state.counters.retrains[0]), "refills": int(runner.state.counters.refills.sum()),
        "device": str(jax.devices()[0]),
    }


def _subprocess(case: str, devices: int, args: argparse.Namespace, cpu: bool) -> dict:
    cmd = [sys.executable, __file__, "--case", case, "--num-devices", str(devices)]
    cmd += ["--batch", str(args.batch), "--hidden", str(args.hidden), "--model-step", str(args.model_step)]
    cmd += ["--reps", str(args.reps), "--seeds", str(args.seeds), "--backend", args.backend]
    cmd += ["--warmup", str(args.warmup), "--evaluations", str(args.evaluations)]
    if cpu:  # the case's rfqd_jax import adds the CPU scheduler flag
        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
    return run_case(cmd, args.timeout, {"case": case, "devices": devices})


def _print_table(rows: list[dict]) -> None:
    for case, unit, key in (("imagine", "generations/s", "generations_per_s"), ("replications", "evaluations/s", "evaluations_per_s")):
        chosen = [r for r in rows if r["case"] == case]
        base = next((r[key] for r in chosen if r["devices"] == 1 and key in r), None)
        print(f"\n{case:<13} {'devices':>7} {unit:>14} {'vs 1 device':>11} {'shards' if case == 'imagine' else 'seeds':>6}")
        for r in chosen:
            if "error" in r:
                print(f"{case:<13} {r['devices']:>7} failed: {r['error'][-80:]}")
                continue
            ratio = f"{r[key] / base:.2f}" if base else "-"
            extra = r["shards"] if case == "imagine" else r["seeds"]
            print(f"{case:<13} {r['devices']:>7} {r[key]:>14.2f} {ratio:>11} {extra:>6}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--imagine-devices", type=int, nargs="+", default=[1, 2, 4, 8], help="device counts of imagine")
    parser.add_argument("--replication-devices", type=int, nargs="+", default=[1, 2, 4], help="device counts of replications")
    parser.add_argument("--batch", type=int, default=256, help="candidates per imagined generation")
    parser.add_argument("--hidden", type=int, default=128, help="width of the model's two hidden layers")
    parser.add_argument("--model-step", type=int, default=10, help="control steps per model step (300 per gait)")
    parser.add_argument("--reps", type=int, default=5, help="timed generations (the fastest is kept)")
    parser.add_argument("--seeds", type=int, default=4, help="seeds of the replication cases (a multiple of every count)")
    parser.add_argument("--backend", default=None, help="world of the replications (default: mujoco on CPU, mjx on GPU)")
    parser.add_argument("--warmup", type=int, default=10, help="evaluations before timing")
    parser.add_argument("--evaluations", type=int, default=6, help="timed evaluations per seed")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per case")
    parser.add_argument("--out", default=None, help="JSON output path")
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--num-devices", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case == "imagine":
        print(json.dumps(_imagine_case(args.num_devices, args.batch, args.hidden, args.model_step, args.reps)))
        return
    if args.case == "replications":
        print(json.dumps(_replications_case(args.num_devices, args.seeds, args.backend, args.warmup, args.evaluations)))
        return
    import jax

    cpu = jax.default_backend() == "cpu"
    args.backend = args.backend or ("mujoco" if cpu else "mjx")
    available = 10**6 if cpu else jax.device_count()
    cases = [("imagine", d) for d in args.imagine_devices if d <= available]
    cases += [("replications", d) for d in args.replication_devices if d <= available]
    rows = []
    for case, devices in cases:
        rows.append(_subprocess(case, devices, args, cpu))
        print(json.dumps(rows[-1]), flush=True)
    _print_table(rows)
    if args.out:
        write_results(
            args.out, rows, overrides=OVERRIDES, backend=args.backend, fake_cpu_devices=cpu,
            batch=args.batch, hidden=args.hidden, model_step=args.model_step,
        )


if __name__ == "__main__":
    main()
