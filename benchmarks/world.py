"""World speed: MuJoCo C single robot, MJX single robot, MJX batched from resets.

Each case runs in its own subprocess with a timeout (vmapped MJX on some CPU jaxlibs can
hang), and reports physics steps per second and milliseconds per behaviour (settle + gait,
default 0.5 s + 3 s at sim_dt 0.005 = 700 physics steps). Prints a table, writes JSON.

    python benchmarks/world.py --out benchmarks/results/world_cpu.json
    python benchmarks/world.py --batches 64 1024 4096 --out benchmarks/results/world_gpu.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from harness import run_case, write_results


CASES = ("mujoco_c", "mujoco_c_stepped", "mujoco_c_device_helpers", "mjx_single", "mjx_batch")
"""``mujoco_c_stepped``: the C backend stepping from Python one control step at a time (as it
does with obstacles or an observer, here a no-op observer), against ``mujoco_c``'s one
``rollout`` call per behaviour. ``mujoco_c_device_helpers``: the C backend with its jitted
helpers moved from the host CPU to the default device (the accelerator), as they ran before.
Both for side-by-side ratios."""


def _run_case(case: str, batch: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from rfqd_jax.config import ArenaConfig, ControllerConfig, WorldConfig
    from rfqd_jax.world.scene import build_scene
    from rfqd_jax.world.timing import BehaviourTiming

    world_cfg = WorldConfig()
    timing = BehaviourTiming.from_config(world_cfg)
    physics_steps = (timing.settle_steps + timing.gait_steps) * timing.substeps
    scene = build_scene(world_cfg, ArenaConfig())
    params = jnp.asarray(np.random.default_rng(0).uniform(size=(batch, 36)), jnp.float32)
    if case.startswith("mujoco_c"):
        from rfqd_jax.world.mujoco_world import MujocoWorld

        world = MujocoWorld(scene, world_cfg, ControllerConfig())
        if case == "mujoco_c_device_helpers":
            world._robots._host = jax.devices()[0]
        observer = (lambda m, d: None) if case == "mujoco_c_stepped" else None
        world.execute(params[0], observer)
        run = lambda: [world.execute(p, observer) for p in params]  # noqa: E731
        compile_s = 0.0
    elif case == "mjx_single":
        from rfqd_jax.world.mjx_world import MjxWorld

        world = MjxWorld(scene, world_cfg, ControllerConfig())
        t = time.perf_counter()
        jax.block_until_ready(world.execute(params[0]))
        compile_s = time.perf_counter() - t
        run = lambda: jax.block_until_ready([world.execute(p) for p in params])  # noqa: E731
    else:
        from rfqd_jax.world.mjx_world import MjxBatchWorld

        world = MjxBatchWorld(scene, world_cfg, ControllerConfig())
        t = time.perf_counter()
        jax.block_until_ready(world.evaluate_from_reset(params))
        compile_s = time.perf_counter() - t
        run = lambda: jax.block_until_ready(world.evaluate_from_reset(params))  # noqa: E731
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        run()
        times.append(time.perf_counter() - t)
    best = float(np.median(times))
    return {
        "case": case,
        "robots": batch,
        "physics_steps_per_behaviour": physics_steps,
        "seconds": best,
        "env_steps_per_s": batch * physics_steps / best,
        "ms_per_behaviour": 1e3 * best / batch,
        "compile_s": compile_s,
        "device": str(jax.devices()[0]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, nargs="+", default=[64], help="MJX batch sizes")
    parser.add_argument("--sequential", type=int, default=20, help="behaviours timed for the single-robot cases")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per case")
    parser.add_argument("--out", default=None, help="JSON output path")
    parser.add_argument(
        "--cases", nargs="+", choices=CASES, default=["mujoco_c", "mujoco_c_stepped", "mjx_single", "mjx_batch"], help="which cases to run"
    )
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--batch", type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        print(json.dumps(_run_case(args.case, args.batch, args.repeats)))
        return
    cases = [(c, args.sequential) for c in CASES[:-1] if c in args.cases]
    cases += [("mjx_batch", b) for b in args.batches if "mjx_batch" in args.cases]
    rows = []
    for case, batch in cases:
        cmd = [sys.executable, __file__, "--case", case, "--batch", str(batch), "--repeats", str(args.repeats)]
        rows.append(run_case(cmd, args.timeout, {"case": case, "robots": batch}))
    print(f"{'case':<24} {'robots':>7} {'env-steps/s':>12} {'ms/behaviour':>13} {'compile s':>10}")
    for r in rows:
        if "error" in r:
            print(f"{r['case']:<24} {r['robots']:>7} {'failed: ' + r['error'][-60:]}")
        else:
            print(f"{r['case']:<24} {r['robots']:>7} {r['env_steps_per_s']:>12,.0f} {r['ms_per_behaviour']:>13.2f} {r['compile_s']:>10.1f}")
    if args.out:
        write_results(args.out, rows)

if __name__ == "__main__":
    main()
