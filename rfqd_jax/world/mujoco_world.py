"""MuJoCo C backend: S robots, each in its own scene, stepped together in C on a pool of threads.

:class:`MujocoSeedWorlds` holds the S robots' simulator states as the rows of one
``mujoco.batch.Batch`` (each row a robot's full ``mjSTATE_INTEGRATION`` state, warm start
included) and executes their S behaviours (settle + gait) in ONE ``Batch.rollout`` call: C
only, the robots spread over the batch's threads, no Python per physics step. A collision
is read per physics step from the obstacles' contact sensors (:mod:`rfqd_jax.world.scene`)
in the recorded ``sensordata``. MuJoCo makes the results bit for bit those of stepping each
robot alone, at any thread count. :class:`MujocoWorld` is the one-robot face of the same code
(S = 1), the :class:`~rfqd_jax.world.base.World` of render, evaluate and the examples.

``mujoco.rollout.Rollout`` would run the same physics, but its ``MjData`` belong to its
threads and it returns no warm start: a robot's next behaviour could not continue bit for bit.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import batch as mj_batch

from rfqd_jax.config import ControllerConfig, WorldConfig
from rfqd_jax.controller import target_trajectory
from rfqd_jax.seed_axis import take_seed
from rfqd_jax.state import pose_from_qpos
from rfqd_jax.types import Array, Params
from rfqd_jax.world.base import BehaviourResult
from rfqd_jax.world.outcome import summarise
from rfqd_jax.world.scene import Scene
from rfqd_jax.world.timing import BehaviourTiming

_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
_pose_from_qpos = jax.jit(pose_from_qpos)
Observer = Callable[[mujoco.MjModel, mujoco.MjData], None]
"""Called with a robot's model and data after each of its control steps (e.g. to render frames)."""


def thread_count(threads: int, robots: int) -> int:
    """Threads that step ``robots`` robots: ``threads``, or for 0 one per robot up to this process's cores."""
    if threads > 0:
        return threads
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, min(robots, cores))


def _control_step(model: mujoco.MjModel, data: mujoco.MjData, ctrl: np.ndarray, substeps: int, sensors: np.ndarray) -> bool:
    """Apply ``ctrl`` (nu,) for one control period from Python; True if an obstacle contact penetrated.

    The collision is read as in the rollout: an obstacle's contact sensor below 0 after a physics step.
    """
    data.ctrl[:] = ctrl
    hit = False
    for _ in range(substeps):
        mujoco.mj_step(model, data)
        hit |= bool(np.any(data.sensordata[sensors] < 0))
    return hit


class MujocoSeedWorlds:
    """S robots on the MuJoCo C simulator, one scene each; the S-robot world of the runner.

    A robot whose behaviour goes non-finite is flagged ``nan`` (decided from its qpos and qvel at
    every control step: the scene keeps MuJoCo from resetting an unstable simulation behind its
    back) and its state is rolled back to the one before the behaviour; the other robots keep
    theirs. The pool of threads is made once, with the world; :meth:`close` (or leaving a
    ``with`` block) ends it.

    The small jitted helpers (gait targets, outcome summary, poses) run on the host CPU, next to
    the simulator: on a GPU machine each would otherwise pay a dispatch and two transfers per
    behaviour. Their outputs are uncommitted, so jitted consumers move them where they run.

    Args:
        scenes: S scenes of one structure (the same obstacle count; column positions may differ).
        world: step sizes and durations; ``world.threads`` sizes the pool unless ``threads`` is given.
        controller: the gait controller.
        threads: threads of the pool, the caller's included (0: one per robot up to the cores).
    """

    def __init__(
        self, scenes: list[Scene], world: WorldConfig, controller: ControllerConfig, threads: int | None = None
    ) -> None:
        self._models = [s.model for s in scenes]
        self._sensors = scenes[0].obstacle_sensors
        if any(s.obstacle_sensors.size != self._sensors.size for s in scenes):
            raise ValueError("the seeds' scenes have different numbers of obstacles")
        self._world = world
        self._timing = BehaviourTiming.from_config(world)
        self._host = jax.local_devices(backend="cpu")[0]
        nthread = thread_count(world.threads if threads is None else threads, len(scenes))
        self._batch: mj_batch.Batch | None = mj_batch.Batch(self._models[0], nsim=len(scenes), nthread=nthread)
        self._batch.set_models(self._models)
        self._state = self._batch.state  # (S, state size): the live rows, one robot each
        self._qpos, self._qvel = self._batch.bind("qpos"), self._batch.bind("qvel")  # views of the rows
        self._step_data: list[mujoco.MjData] = []  # made on the first stepped behaviour
        gait = partial(target_trajectory, num_steps=self._timing.gait_steps, ctrl_dt=world.ctrl_dt, config=controller)
        self._targets = jax.jit(jax.vmap(gait))
        self._summarise = jax.jit(jax.vmap(partial(summarise, torso_min_height=world.torso_min_height)))
        self.reset(np.ones(len(scenes), bool))

    @property
    def size(self) -> int:
        """S, the number of robots."""
        return len(self._models)

    @property
    def threads(self) -> int:
        """Threads of the pool, the caller's included."""
        return self._live().nthread

    def close(self) -> None:
        """End the pool of threads; the world cannot step afterwards."""
        self._batch = None

    def __enter__(self) -> "MujocoSeedWorlds":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _live(self) -> mj_batch.Batch:
        if self._batch is None:
            raise RuntimeError("the world was closed")
        return self._batch

    def poses(self) -> Array:
        """(S, 3) world poses of the torsos."""
        with jax.default_device(self._host):
            return _pose_from_qpos(jnp.asarray(self._qpos, jnp.float32))

    def reset(self, mask: np.ndarray) -> None:
        """Put the robots where ``mask`` (S,) is True back at the model's initial pose at the origin, at rest."""
        ids = np.flatnonzero(np.asarray(mask, bool)).astype(np.int32)
        if ids.size:
            self._live().reset(ids)

    def get_state(self) -> dict[str, Any]:
        """Every robot's full integration state (qpos, qvel, act, warm start, time, ...), stacked (S, state size)."""
        return {"mujoco_state": self._state.copy()}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`; each robot's next behaviour continues bit for bit."""
        rows = np.asarray(state["mujoco_state"], np.float64)
        if rows.shape != self._state.shape:
            raise ValueError(f"the saved MuJoCo state has shape {rows.shape}, this world {self._state.shape}")
        self._state[:] = rows

    def execute(self, params: Params, observer: Observer | None = None) -> BehaviourResult:
        """Settle each robot at the neutral stance, then run the gait of its row of ``params`` (S, 36).

        Without an ``observer`` the S behaviours run in one rollout call. With one, each robot is
        stepped from Python, one control step at a time, and ``observer`` is called after each
        (the same physics bit for bit). Returns the results with a leading axis S.
        """
        backup = self._state.copy()
        with jax.default_device(self._host):
            actions = np.asarray(self._targets(jnp.asarray(np.asarray(params), jnp.float32)), np.float64)
        if observer is None:
            qpos, qvel, hits = self._roll_out(actions)
        else:
            qpos, qvel, hits = self._step_through(actions, observer)
        with jax.default_device(self._host):
            result = self._summarise(jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(actions, jnp.float32), jnp.asarray(hits))
        diverged = np.asarray(result.nan)
        if diverged.any():
            self._state[diverged] = backup[diverged]
        return result

    def _controls(self, actions: np.ndarray) -> np.ndarray:
        """(S, physics steps, nu) controls: zeros while settling, then each gait target held for its substeps."""
        timing = self._timing
        settle = np.zeros((actions.shape[0], timing.settle_steps, actions.shape[-1]))
        return np.concatenate([settle, actions], axis=1).repeat(timing.substeps, axis=1)

    def _roll_out(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every robot's settle and gait in one rollout call.

        Returns qpos (S, G + 1, nq) and qvel (S, G + 1, nv) after settling and after each gait
        control step (float32), and (S,) whether an obstacle contact penetrated in any physics step.
        """
        timing, batch = self._timing, self._live()
        ctrl = self._controls(actions)
        start_qpos, start_qvel = self._qpos.copy(), self._qvel.copy()
        record = ("qpos", "qvel", "sensordata") if self._sensors.size else ("qpos", "qvel")
        out = batch.rollout(ctrl.shape[1], ctrl, record=record)
        # out[k] follows physics step k + 1; the frames are the states after settling and after each control step
        frames = slice(timing.settle_steps * timing.substeps, None, timing.substeps)
        qpos = np.concatenate([start_qpos[:, None], out["qpos"]], axis=1)[:, frames]
        qvel = np.concatenate([start_qvel[:, None], out["qvel"]], axis=1)[:, frames]
        hits = np.zeros(len(ctrl), bool)
        if self._sensors.size:
            hits = (out["sensordata"][..., self._sensors] < 0).any(axis=(1, 2))
        with np.errstate(over="ignore"):  # a diverged state's values beyond float32 become inf, flagged as such
            return qpos.astype(np.float32), qvel.astype(np.float32), hits

    def _step_through(self, actions: np.ndarray, observer: Observer) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_roll_out`'s outputs, each robot stepped from Python with ``observer`` after every control step."""
        if not self._step_data:
            self._step_data = [mujoco.MjData(m) for m in self._models]
        timing, zero = self._timing, np.zeros(actions.shape[-1])
        qpos, qvel, hits = [], [], []
        for robot, (model, data) in enumerate(zip(self._models, self._step_data)):
            mujoco.mj_setState(model, data, self._state[robot], _STATE_SPEC)
            step = partial(_control_step, model, data, substeps=timing.substeps, sensors=self._sensors)
            hit = False
            for _ in range(timing.settle_steps):
                hit |= step(zero)
                observer(model, data)
            frames = [(data.qpos.copy(), data.qvel.copy())]
            for ctrl in actions[robot]:
                hit |= step(ctrl)
                frames.append((data.qpos.copy(), data.qvel.copy()))
                observer(model, data)
            mujoco.mj_getState(model, data, self._state[robot], _STATE_SPEC)
            qpos.append([f[0] for f in frames])
            qvel.append([f[1] for f in frames])
            hits.append(hit)
        with np.errstate(over="ignore"):  # as in _roll_out
            return np.asarray(qpos, np.float32), np.asarray(qvel, np.float32), np.asarray(hits)


class MujocoWorld:
    """A :class:`~rfqd_jax.world.base.World` on the MuJoCo C simulator: :class:`MujocoSeedWorlds` of one robot.

    Attributes:
        model: the scene's compiled model (for a renderer).
        ctrl_dt: seconds per control step.
    """

    def __init__(self, scene: Scene, world: WorldConfig, controller: ControllerConfig) -> None:
        self._robots = MujocoSeedWorlds([scene], world, controller, threads=1)
        self.model = scene.model
        self.ctrl_dt = world.ctrl_dt

    @property
    def pose(self) -> Array:
        """World pose (3,) of the torso."""
        return self._robots.poses()[0]

    def reset(self) -> None:
        """Back to the model's initial pose at the origin, at rest."""
        self._robots.reset(np.ones(1, bool))

    def get_state(self) -> dict[str, Any]:
        """Full integration state (qpos, qvel, act, warm start, time, ...) as one array."""
        return {"mujoco_state": self._robots.get_state()["mujoco_state"][0]}

    def set_state(self, saved: dict[str, Any]) -> None:
        """Restore :meth:`get_state`; the next behaviour continues bit for bit."""
        self._robots.set_state({"mujoco_state": np.asarray(saved["mujoco_state"], np.float64)[None]})

    def execute(self, params: Params, observer: Observer | None = None) -> BehaviourResult:
        """Settle at the neutral stance, then run the gait of ``params`` (36,).

        ``observer``, if given, is called after every control step (e.g. to render frames).
        """
        result = self._robots.execute(np.asarray(params)[None], observer)
        with jax.default_device(self._robots._host):
            return take_seed(result, 0)
