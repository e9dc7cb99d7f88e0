"""Plain MuJoCo (C) backend: one robot stepping alone, far faster than MJX for that."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from rfqd_jax.config import ControllerConfig, WorldConfig
from rfqd_jax.controller import target_trajectory
from rfqd_jax.state import pose_from_qpos
from rfqd_jax.types import Array, Params
from rfqd_jax.world.base import BehaviourResult
from rfqd_jax.world.outcome import summarise_jit
from rfqd_jax.world.scene import Scene
from rfqd_jax.world.timing import BehaviourTiming

_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
_FULL_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS  # the state rollout() takes and returns per step
_pose_from_qpos = jax.jit(pose_from_qpos)


class MujocoWorld:
    """A :class:`~rfqd_jax.world.base.World` on the MuJoCo C simulator.

    A behaviour whose physics goes non-finite is flagged ``nan`` (decided from its qpos and qvel
    at every control step: the scene keeps MuJoCo from resetting an unstable simulation behind
    its back) and the simulator is rolled back to the state before it, so the reset-free run
    can go on from a physical state.

    Without obstacles or an observer a behaviour's physics steps run in one call to MuJoCo's
    ``rollout`` (C, no Python per step: bit for bit the same as stepping here, ~1.1x faster on
    a 2-core CPU); with obstacles each step is checked for contact, so those step one by one.

    Its small jitted helpers (gait targets, outcome summary, pose) run on the host CPU, next to
    the simulator: on a GPU machine each would otherwise pay a dispatch and two transfers per
    behaviour. Their outputs are uncommitted, so jitted consumers move them where they run.
    """

    def __init__(self, scene: Scene, world: WorldConfig, controller: ControllerConfig) -> None:
        self._model = scene.model
        self._data = mujoco.MjData(self._model)
        self._obstacles = scene.obstacle_geoms
        self._world = world
        self._timing = BehaviourTiming.from_config(world)
        self._host = jax.local_devices(backend="cpu")[0]
        # where qpos and qvel lie in a full-physics state vector (time comes first)
        time_size = mujoco.mj_stateSize(self._model, mujoco.mjtState.mjSTATE_TIME)
        self._qpos = slice(time_size, time_size + self._model.nq)
        self._qvel = slice(self._qpos.stop, self._qpos.stop + self._model.nv)
        self._full_size = mujoco.mj_stateSize(self._model, _FULL_SPEC)
        self._targets = jax.jit(
            lambda p: target_trajectory(p, self._timing.gait_steps, world.ctrl_dt, controller)
        )
        self.reset()

    @property
    def pose(self) -> Array:
        """World pose (3,) of the torso."""
        with jax.default_device(self._host):
            return _pose_from_qpos(jnp.asarray(self._data.qpos, jnp.float32))

    def reset(self) -> None:
        """Back to the model's initial pose at the origin, at rest."""
        mujoco.mj_resetData(self._model, self._data)
        mujoco.mj_forward(self._model, self._data)

    def get_state(self) -> dict[str, Any]:
        """Full integration state (qpos, qvel, act, warm-start, time, ...) as one array."""
        buf = np.empty(mujoco.mj_stateSize(self._model, _STATE_SPEC), np.float64)
        mujoco.mj_getState(self._model, self._data, buf, _STATE_SPEC)
        return {"mujoco_state": buf}

    def set_state(self, saved: dict[str, Any]) -> None:
        """Restore :meth:`get_state`; the next behaviour continues bit for bit."""
        mujoco.mj_setState(self._model, self._data, np.asarray(saved["mujoco_state"], np.float64), _STATE_SPEC)
        mujoco.mj_forward(self._model, self._data)

    def _control_step(self, ctrl: np.ndarray) -> bool:
        """Apply ``ctrl`` for one control period; True if an obstacle contact penetrated."""
        m, d = self._model, self._data
        d.ctrl[:] = ctrl
        hit = False
        for _ in range(self._timing.substeps):
            mujoco.mj_step(m, d)
            if self._obstacles.size and d.ncon:
                geoms = d.contact.geom[: d.ncon]
                touching = np.isin(geoms, self._obstacles).any(axis=1) & (d.contact.dist[: d.ncon] < 0)
                hit = hit or bool(touching.any())
        return hit

    def _roll_out(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Settle and gait in one ``rollout`` call; qpos (G+1, nq) and qvel (G+1, nv) at the gait's control steps.

        ``rollout`` steps ``self._data`` itself, so it ends in the state (warm start included) that
        stepping here would leave.
        """
        m, d, timing = self._model, self._data, self._timing
        ctrl = np.concatenate([np.zeros((timing.settle_steps, m.nu)), actions]).repeat(timing.substeps, axis=0)
        start = np.empty(self._full_size, np.float64)
        mujoco.mj_getState(m, d, start, _FULL_SPEC)
        states, _ = rollout.rollout(m, d, start, ctrl, initial_warmstart=d.qacc_warmstart.copy())
        # states[0, k] follows physics step k + 1; the frames are the states after settling and after each control step
        frames = np.concatenate([start[None], states[0]])[timing.settle_steps * timing.substeps :: timing.substeps]
        with np.errstate(over="ignore"):  # a diverged state's values beyond float32 become inf, flagged as such
            return frames[:, self._qpos].astype(np.float32), frames[:, self._qvel].astype(np.float32)

    def _step_through(
        self, actions: np.ndarray, observer: Callable[[mujoco.MjModel, mujoco.MjData], None] | None
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """Settle and gait one control step at a time: qpos (G+1, nq), qvel (G+1, nv), and whether an obstacle was hit."""
        hit = False
        zero = np.zeros(self._model.nu)
        for _ in range(self._timing.settle_steps):
            hit |= self._control_step(zero)
            if observer is not None:
                observer(self._model, self._data)
        qpos = [self._data.qpos.copy()]
        qvel = [self._data.qvel.copy()]
        for ctrl in actions:
            hit |= self._control_step(ctrl)
            qpos.append(self._data.qpos.copy())
            qvel.append(self._data.qvel.copy())
            if observer is not None:
                observer(self._model, self._data)
        with np.errstate(over="ignore"):  # as in _roll_out
            return np.asarray(qpos, np.float32), np.asarray(qvel, np.float32), hit

    def execute(
        self, params: Params, observer: Callable[[mujoco.MjModel, mujoco.MjData], None] | None = None
    ) -> BehaviourResult:
        """Settle at the neutral stance, then run the gait of ``params`` (36,).

        ``observer``, if given, is called after every control step (e.g. to render frames).
        """
        backup = self.get_state()
        with jax.default_device(self._host):
            actions = np.asarray(self._targets(jnp.asarray(np.asarray(params), jnp.float32)), np.float64)
        if observer is None and not self._obstacles.size:
            (qpos_arr, qvel_arr), hit = self._roll_out(actions), False
        else:
            qpos_arr, qvel_arr, hit = self._step_through(actions, observer)
        with jax.default_device(self._host):
            result = summarise_jit(
                jnp.asarray(qpos_arr), jnp.asarray(qvel_arr), jnp.asarray(actions, jnp.float32),
                jnp.asarray(hit), torso_min_height=self._world.torso_min_height,
            )
        if bool(result.nan):
            self.set_state(backup)
        return result
