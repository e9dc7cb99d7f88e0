"""Accuracy of the model time step: predicted vs real final displacement for n = 1, 2, 5, 10.

Behaviours are executed from the reset pose in the MuJoCo C world (random genotypes, genes
in [0, 1]); one model per n is trained on the same training behaviours and imagines the
held-out ones. Reported per n: mean final-displacement error as a fraction of the rms
displacement spread, median yaw error, training time and time of one imagined generation.

    python benchmarks/model_step.py --out benchmarks/results/model_step_cpu.json
    python benchmarks/model_step.py --hidden 500 500 --precisions default highest --out benchmarks/results/model_step_gpu.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.config import ArenaConfig, ControllerConfig, ModelConfig, WorldConfig
from rfqd_jax.model.imagination import imagine
from rfqd_jax.model.model_state import init_model_state
from rfqd_jax.model.replay_buffer import add_trajectories, init_buffer
from rfqd_jax.model.training import train
from rfqd_jax.seed_axis import stack_trees, take_seed
from rfqd_jax.state import wrap_angle
from rfqd_jax.world.mujoco_world import MujocoWorld
from rfqd_jax.world.scene import build_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[1, 2, 5, 10])
    parser.add_argument("--train", type=int, default=300, help="training behaviours")
    parser.add_argument("--test", type=int, default=100, help="held-out behaviours")
    parser.add_argument("--hidden", type=int, nargs="+", default=[128, 128])
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument(
        "--precisions", nargs="+", choices=["default", "highest"], default=["default"],
        help="matmul precisions to imagine at (the GPU's default is TF32; the CPU computes float32 either way)",
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args()

    world_cfg = WorldConfig()
    world = MujocoWorld(build_scene(world_cfg, ArenaConfig()), world_cfg, ControllerConfig())
    params = np.random.default_rng(0).uniform(size=(args.train + args.test, 36)).astype(np.float32)
    results = []
    for p in params:
        world.reset()
        results.append(world.execute(jnp.asarray(p)))
    data = jax.tree.map(lambda *x: np.stack(x), *results)
    true = data.local_end_pose[args.train :]
    spread = float(np.sqrt(np.mean(np.sum((true[:, :2] - true[:, :2].mean(0)) ** 2, axis=1))))
    start = jnp.asarray(data.trajectory.states[: args.train, 0].mean(axis=0))
    steps = data.trajectory.actions.shape[1]
    rows = []
    for n in args.steps:
        cfg = ModelConfig(
            model_step=n, hidden_sizes=tuple(args.hidden), batch_size=256, learning_rate=3e-3,
            steps_per_epoch=50, max_epochs=args.epochs, replay_capacity=args.train * (steps // n),
        )
        trajs = jax.tree.map(lambda x: jnp.asarray(x[: args.train]), data.trajectory)
        buffer = add_trajectories(init_buffer(cfg.replay_capacity, n), trajs, n)
        t0 = time.perf_counter()
        one = stack_trees([init_model_state(jax.random.key(1), cfg)]), stack_trees([buffer]), jax.random.key(2)[None]
        states, (report,) = train(*one, cfg)
        state = take_seed(states, 0)
        train_s = time.perf_counter() - t0
        for name in args.precisions:
            precision = None if name == "default" else name
            fn = lambda q, p=precision: imagine(state, q, start, cfg, ControllerConfig(), world_cfg.ctrl_dt, steps, p)  # noqa: E731
            pred = jax.block_until_ready(fn(jnp.asarray(params[args.train :])))
            batch = jnp.asarray(np.random.default_rng(1).uniform(size=(1024, 36)), jnp.float32)
            jax.block_until_ready(fn(batch))
            t0 = time.perf_counter()
            jax.block_until_ready(fn(batch))
            gen_s = time.perf_counter() - t0
            err = np.linalg.norm(np.asarray(pred.final_pose[:, :2]) - true[:, :2], axis=1)
            yaw = np.abs(np.asarray(wrap_angle(pred.final_pose[:, 2] - true[:, 2])))
            rows.append({
                "model_step": n, "model_steps": steps // n, "precision": name,
                "error_over_spread": float(err.mean() / spread), "median_error_m": float(np.median(err)),
                "median_yaw_error": float(np.median(yaw)), "epochs": report.epochs, "train_s": train_s,
                "generation_1024_s": gen_s,
            })
            r = rows[-1]
            print(f"n={n:>2} K={r['model_steps']:>3} {name:>7}: error/spread {r['error_over_spread']:.3f}, "
                  f"median {100 * r['median_error_m']:.1f} cm, yaw {r['median_yaw_error']:.3f} rad, "
                  f"{r['epochs']} epochs in {train_s:.0f} s, 1,024 imagined in {gen_s * 1e3:.1f} ms")
    if args.out:
        meta = {"date": datetime.date.today().isoformat(), "machine": platform.platform(), "device": str(jax.devices()[0]),
                "jax": jax.__version__, "spread_m": spread, "train": args.train, "test": args.test, "hidden": args.hidden}
        with open(args.out, "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
