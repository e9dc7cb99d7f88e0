"""What the benchmark scripts share: one case per subprocess with a timeout, machine metadata, JSON."""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
from typing import Any

SMALL_RF_QD = [
    "model.hidden_sizes=[32, 32]",
    "model.model_step=10",
    "model.max_epochs=4",
    "model.replay_capacity=4000",
    "imagination.batch_size=64",
    "imagination.num_added=8",
    "imagination.max_generations=4",
    "imagination.candidate_capacity=16",
    "loop.algorithm=rf_qd",
    "loop.random_init=4",
    "loop.retrain_every=5",
]
"""RF-QD with a small model, short refills and frequent retrains: the replication benchmarks' config."""


def run_case(cmd: list[str], timeout: float, label: dict[str, Any], env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run ``cmd`` (a script printing one JSON line; ``env``: its environment) with a timeout; a failure becomes ``label`` + ``error``."""
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {**label, "error": f"timeout after {timeout} s"}
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {**label, "error": proc.stderr[-500:]}


def write_results(path: str, rows: list[dict[str, Any]], **extra: Any) -> None:
    """``{"meta": machine, versions, date and extra, "rows": rows}`` as JSON at ``path``."""
    import jax

    meta = {
        "date": datetime.date.today().isoformat(),
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "device": str(jax.devices()[0]),
        "jax": jax.__version__,
        "python": platform.python_version(),
        **extra,
    }
    with open(path, "w") as fh:
        json.dump({"meta": meta, "rows": rows}, fh, indent=2)


def bare_physics_seconds(config: Any, repeats: int = 5) -> float:
    """The floor of a real evaluation: median seconds of ONE behaviour's physics (settle and gait)
    as a single ``mujoco.rollout`` call from the reset pose, no Python around it.

    The controls are a random genotype's gait targets, as the world computes them; the scene,
    timing and controller are those of ``config`` (a :class:`rfqd_jax.config.Config`; seed 0's
    column layout).
    """
    import time

    import mujoco
    import numpy as np
    from mujoco import rollout

    from rfqd_jax import arenas
    from rfqd_jax.controller import target_trajectory
    from rfqd_jax.world.scene import build_scene
    from rfqd_jax.world.timing import BehaviourTiming

    scene = build_scene(config.world, config.arena, arenas.columns(arenas.build_arena(config.arena, 0)))
    timing = BehaviourTiming.from_config(config.world)
    params = np.random.default_rng(0).uniform(size=36).astype(np.float32)
    actions = np.asarray(target_trajectory(params, timing.gait_steps, config.world.ctrl_dt, config.controller), np.float64)
    model, data = scene.model, mujoco.MjData(scene.model)
    ctrl = np.concatenate([np.zeros((timing.settle_steps, model.nu)), actions]).repeat(timing.substeps, axis=0)
    mujoco.mj_forward(model, data)
    start = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, start, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    times = []
    for _ in range(repeats + 1):  # the first call warms the caches
        begin = time.perf_counter()
        rollout.rollout(model, data, start, ctrl)
        times.append(time.perf_counter() - begin)
    return float(np.median(times[1:]))
