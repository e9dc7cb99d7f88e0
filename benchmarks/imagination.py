"""Imagination speed: imagined generations per second, the bare-scan floor, training, matmul peak.

One generation = one :func:`rfqd_jax.model.imagination.imagine` call over a batch of
candidates. Every row also times the "bare floor": a jitted ``lax.scan`` doing the same
ensemble matmuls (E, B, 46 + 18 n) -> hidden -> (E, B, 49) and nothing else (no
normalisation, pose integration, disagreement or controller). FLOPs count the
multiply-adds of the mean path, 2 * E * B * K * sum(in * out). Also timed: one
``train_epoch`` and one hold-out ``evaluate`` of the default config on a buffer of the
default capacity holding 100 behaviours of 300 steps, and a big jitted matmul as the
machine's matmul peak. Each time is the fastest of several calls, imagine() and its bare floor
taking turns, and all timings of one run come from one process, so their ratios are
comparable even when the machine is shared.

    python benchmarks/imagination.py --quick --out benchmarks/results/imagination_cpu.json
    python benchmarks/imagination.py --out benchmarks/results/imagination_gpu.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.config import ControllerConfig, ModelConfig
from rfqd_jax.model.imagination import imagine
from rfqd_jax.model.normalizer import Normalizer
from rfqd_jax.model.replay_buffer import add_trajectories, holdout_mask, init_buffer, input_dim
from rfqd_jax.model.epoch import evaluate, train_epoch
from rfqd_jax.model.model_state import ModelState, fit_normalizers, init_model_state
from rfqd_jax.state import DELTA_DIM, STATE_DIM
from rfqd_jax.world.base import Trajectory

CONTROL_STEPS = 300  # 3 s gait at 100 Hz
CTRL_DT = 0.01
REFERENCE = {"batch": 1024, "model_step": 1, "members": 4}


def compile_fn(fn: Callable[..., Any], args: tuple) -> tuple[Callable[[], Any], float]:
    """(zero-argument call of ``fn`` on ``args`` compiled ahead of time, compile seconds)."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return (lambda: compiled(*args)), time.perf_counter() - start


def best_times(calls: list[Callable[[], Any]], reps: int) -> list[float]:
    """Fastest of ``reps`` timed runs of each call; the calls take turns so they share the load."""
    times = [[] for _ in calls]
    for _ in range(reps):
        for call, record in zip(calls, times):
            start = time.perf_counter()
            jax.block_until_ready(call())
            record.append(time.perf_counter() - start)
    return [min(t) for t in times]


def mean_path_flops(config: ModelConfig, batch: int, model_steps: int) -> float:
    """Multiply-add FLOPs of the mean path of one rollout."""
    widths = (input_dim(config.model_step),) + tuple(config.hidden_sizes) + (DELTA_DIM,)
    macs = sum(a * b for a, b in zip(widths[:-1], widths[1:]))
    return 2.0 * config.ensemble_size * batch * model_steps * macs


def bench_state(config: ModelConfig, key: jax.Array) -> ModelState:
    """Random weights; small target std keeps the rolled-out states bounded."""
    state = init_model_state(key, config)
    return state.replace(target_normalizer=Normalizer(mean=jnp.zeros(DELTA_DIM), std=jnp.full(DELTA_DIM, 0.01)))


def bare_floor(config: ModelConfig) -> Callable[..., jax.Array]:
    """Scan of the ensemble matmuls alone: carry (E, B, 46), per-step actions (K, B, 18 n)."""
    num_hidden = len(config.hidden_sizes)

    def rollout(params: dict, state: jax.Array, actions: jax.Array, precision: Any) -> jax.Array:
        def step(h: jax.Array, a: jax.Array) -> tuple[jax.Array, None]:
            x = jnp.concatenate([h, jnp.broadcast_to(a, h.shape[:1] + a.shape)], axis=-1)
            for i in range(num_hidden):
                layer = params[f"hidden_{i}"]
                x = jax.nn.relu(jnp.einsum("ebi,eio->ebo", x, layer["kernel"], precision=precision) + layer["bias"][:, None])
            out = jnp.einsum("ebi,eio->ebo", x, params["mean_head"]["kernel"], precision=precision)
            return (out + params["mean_head"]["bias"][:, None])[..., DELTA_DIM - STATE_DIM :], None

        return jax.lax.scan(step, state, actions)[0]

    return rollout


def rollout_row(config: ModelConfig, batch: int, reps: int, precision: Any = None) -> dict[str, Any]:
    """Time imagine() and the bare floor for one (batch, model step, members) point."""
    key = jax.random.key(0)
    state = bench_state(config, key)
    params = jax.random.uniform(jax.random.key(1), (batch, 36))
    start = jnp.zeros(STATE_DIM).at[0].set(0.13).at[3].set(1.0)
    model_steps = CONTROL_STEPS // config.model_step

    def gen(state: ModelState, params: jax.Array, start: jax.Array) -> Any:
        return imagine(state, params, start, config, ControllerConfig(), CTRL_DT, CONTROL_STEPS, precision)

    run_imagine, imagine_compile = compile_fn(gen, (state, params, start))
    h0 = jnp.broadcast_to(start, (config.ensemble_size, batch, STATE_DIM))
    actions = jax.random.normal(jax.random.key(2), (model_steps, batch, 18 * config.model_step))
    floor = bare_floor(config)
    run_bare, _ = compile_fn(lambda p, h, a: floor(p, h, a, precision), (state.params, h0, actions))
    imagine_s, bare_s = best_times([run_imagine, run_bare], reps)
    flops = mean_path_flops(config, batch, model_steps)
    return {
        "batch": batch,
        "model_step": config.model_step,
        "model_steps": model_steps,
        "members": config.ensemble_size,
        "hidden": list(config.hidden_sizes),
        "precision": str(precision or "default"),
        "reps": reps,
        "imagine_s": imagine_s,
        "bare_s": bare_s,
        "generations_per_s": 1.0 / imagine_s,
        "bare_generations_per_s": 1.0 / bare_s,
        "imagine_over_bare": imagine_s / bare_s,
        "gflop": flops / 1e9,
        "imagine_tflops": flops / imagine_s / 1e12,
        "bare_tflops": flops / bare_s / 1e12,
        "imagine_compile_s": imagine_compile,
    }


def training_row(reps: int) -> dict[str, Any]:
    """One train_epoch and one hold-out evaluate of the default config, 30,000 transitions."""
    config = ModelConfig()
    rng = np.random.default_rng(0)
    num, steps = 100, CONTROL_STEPS
    trajectories = Trajectory(
        states=jnp.asarray(rng.normal(size=(num, steps + 1, STATE_DIM)), jnp.float32),
        poses=jnp.asarray(np.cumsum(0.01 * rng.normal(size=(num, steps + 1, 3)), axis=1), jnp.float32),
        actions=jnp.asarray(rng.normal(size=(num, steps, 18)), jnp.float32),
    )
    buffer = add_trajectories(init_buffer(config.replay_capacity, config.model_step), trajectories, config.model_step)
    state = fit_normalizers(init_model_state(jax.random.key(0), config), buffer)
    run_epoch, epoch_compile = compile_fn(lambda s, b, k: train_epoch(s, b, k, config), (state, buffer, jax.random.key(1)))
    mask = holdout_mask(buffer, config.holdout_fraction)
    run_eval, _ = compile_fn(lambda s, b, m: evaluate(s, b, m, config), (state, buffer, mask))
    epoch_s, eval_s = best_times([run_epoch, run_eval], reps)
    widths = (input_dim(1),) + tuple(config.hidden_sizes) + (2 * DELTA_DIM,)
    step_flops = 3 * 2.0 * config.ensemble_size * config.batch_size * sum(a * b for a, b in zip(widths[:-1], widths[1:]))
    return {
        "transitions": int(buffer.count),
        "capacity": config.replay_capacity,
        "steps_per_epoch": config.steps_per_epoch,
        "batch_per_member": config.batch_size,
        "members": config.ensemble_size,
        "hidden": list(config.hidden_sizes),
        "epoch_s": epoch_s,
        "epoch_compile_s": epoch_compile,
        "ms_per_adam_step": 1e3 * epoch_s / config.steps_per_epoch,
        "train_tflops": step_flops * config.steps_per_epoch / epoch_s / 1e12,
        "holdout_transitions": int(mask.sum()),
        "holdout_eval_s": eval_s,
    }


def matmul_peak(size: int, reps: int) -> dict[str, Any]:
    """float32 (size x size) @ (size x size) at the default precision."""
    a = jax.random.normal(jax.random.key(0), (size, size), jnp.float32)
    b = jax.random.normal(jax.random.key(1), (size, size), jnp.float32)
    (seconds,) = best_times([compile_fn(jnp.matmul, (a, b))[0]], reps)
    return {"size": size, "seconds": seconds, "tflops": 2.0 * size**3 / seconds / 1e12}


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else what platform says."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def sweep(quick: bool, batches: list[int], model_steps: list[int], members: list[int]) -> list[tuple[int, int, int]]:
    """(batch, model step, members) points; the reference point comes first."""
    ref = (REFERENCE["batch"], REFERENCE["model_step"], REFERENCE["members"])
    if quick:
        points = [(b, n, e) for b in (64, 256) for n in (10, 3) for e in (2, 4)]
    else:
        points = [(b, n, e) for b in batches for n in model_steps for e in members]
    return [ref] + [p for p in points if p != ref]


def print_table(rows: list[dict[str, Any]], training: dict[str, Any], peak: dict[str, Any]) -> None:
    header = (
        f"{'batch':>6} {'n':>3} {'K':>4} {'E':>2} {'prec':>8} {'gen/s':>9} {'bare gen/s':>10} {'ratio':>6} "
        f"{'TFLOP/s':>8} {'bare':>6}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['batch']:>6} {r['model_step']:>3} {r['model_steps']:>4} {r['members']:>2} {r['precision']:>8} "
            f"{r['generations_per_s']:>9.3f} {r['bare_generations_per_s']:>10.3f} {r['imagine_over_bare']:>6.2f} "
            f"{r['imagine_tflops']:>8.3f} {r['bare_tflops']:>6.3f}"
        )
    print(
        f"\ntrain_epoch ({training['steps_per_epoch']} adamw steps, {training['members']} x {training['batch_per_member']}, "
        f"{training['transitions']} transitions, capacity {training['capacity']}): {training['epoch_s']:.3f} s "
        f"({training['ms_per_adam_step']:.1f} ms/step, {training['train_tflops']:.3f} TFLOP/s); "
        f"hold-out evaluate ({training['holdout_transitions']}): {training['holdout_eval_s']:.3f} s"
    )
    print(f"matmul peak ({peak['size']}^2 float32, default precision): {peak['tflops']:.3f} TFLOP/s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small CPU sweep; the reference point runs once")
    parser.add_argument("--reps", type=int, default=5, help="timed calls per point (the fastest is kept)")
    parser.add_argument("--out", type=str, default=None, help="write the results as JSON here")
    parser.add_argument("--batches", type=int, nargs="+", default=[256, 1024, 4096], help="full sweep: batch sizes")
    parser.add_argument("--model-steps", type=int, nargs="+", default=[1, 10], help="full sweep: model steps n")
    parser.add_argument("--members", type=int, nargs="+", default=[4, 8], help="full sweep: ensemble sizes")
    args = parser.parse_args()
    reps = min(args.reps, 3) if args.quick else args.reps
    cpu = jax.default_backend() == "cpu"
    load_start = os.getloadavg()[0]
    rows = []
    for i, (batch, model_step, members) in enumerate(sweep(args.quick, args.batches, args.model_steps, args.members)):
        config = ModelConfig(ensemble_size=members, model_step=model_step)
        rows.append(rollout_row(config, batch, 1 if (i == 0 and args.quick) else reps))
        print(f"done: batch {batch}, model step {model_step}, members {members}", flush=True)
    if not cpu:  # on the CPU every precision is full float32
        ref = ModelConfig(ensemble_size=REFERENCE["members"], model_step=REFERENCE["model_step"])
        rows.insert(1, rollout_row(ref, REFERENCE["batch"], reps, precision="highest"))
    training = training_row(reps)
    peak = matmul_peak(2048 if cpu else 8192, reps)
    print_table(rows, training, peak)
    if args.out:
        device = jax.devices()[0]
        meta = {
            "date": datetime.datetime.now().isoformat(timespec="seconds"),
            "jax": jax.__version__,
            "backend": jax.default_backend(),
            "device": device.device_kind,
            "num_devices": jax.device_count(),
            "machine": platform.machine(),
            "processor": cpu_model(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "load_average_1m": [load_start, os.getloadavg()[0]],
            "quick": args.quick,
            "control_steps": CONTROL_STEPS,
        }
        with open(args.out, "w") as f:
            json.dump({"meta": meta, "rollouts": rows, "training": training, "matmul_peak": peak}, f, indent=2)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
