"""MJX backend: the same scene, jitted; vmapped over robots for batched evaluation.

One jitted function executes a whole behaviour (settle + gait, ``lax.scan`` over control
steps and physics substeps). :class:`MjxWorld` runs it for the single robot of the
reset-free loop; :class:`MjxBatchWorld` vmaps it, from the reset pose (baselines, ground
truth, MAP-Elites) or from many robots' current states (replications stepped together).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from rfqd_jax.config import ControllerConfig, WorldConfig
from rfqd_jax.controller import target_trajectory
from rfqd_jax.sharding import first_device
from rfqd_jax.state import pose_from_qpos
from rfqd_jax.types import Array, Params
from rfqd_jax.world.base import BehaviourResult
from rfqd_jax.world.outcome import summarise
from rfqd_jax.world.quiet_mjx import mjx
from rfqd_jax.world.scene import Scene
from rfqd_jax.world.timing import BehaviourTiming


def _contacts(data: mjx.Data) -> Any:
    """The contact struct of an MJX data (moved under ``_impl`` in recent MJX)."""
    impl = getattr(data, "_impl", None)
    return impl.contact if impl is not None and hasattr(impl, "contact") else data.contact


def _obstacle_hit(data: mjx.Data, obstacles: np.ndarray) -> Array:
    """True if any contact between an obstacle geom and the robot penetrates."""
    if obstacles.size == 0:
        return jnp.zeros((), bool)
    contact = _contacts(data)
    involved = jnp.isin(contact.geom, jnp.asarray(obstacles)).any(axis=-1)
    return jnp.any(involved & (contact.dist < 0))


def execute_behaviour(
    model: mjx.Model,
    data: mjx.Data,
    params: Params,
    *,
    obstacles: np.ndarray,
    timing: BehaviourTiming,
    world: WorldConfig,
    controller: ControllerConfig,
) -> tuple[mjx.Data, BehaviourResult]:
    """Settle, then run the gait of ``params`` (36,) from ``data``; pure and jittable.

    Returns the data after the behaviour (rolled back to the input data when the physics went
    non-finite, so the robot stays in a physical state) and the behaviour's result.
    """
    actions = target_trajectory(params, timing.gait_steps, world.ctrl_dt, controller)

    def control_step(d: mjx.Data, ctrl: Array) -> tuple[mjx.Data, tuple[Array, Array, Array]]:
        d = d.replace(ctrl=ctrl)

        def substep(dd: mjx.Data, _: None) -> tuple[mjx.Data, Array]:
            dd = mjx.step(model, dd)
            return dd, _obstacle_hit(dd, obstacles)

        d, hits = jax.lax.scan(substep, d, None, length=timing.substeps)
        return d, (d.qpos, d.qvel, jnp.any(hits))

    settle_ctrl = jnp.zeros((timing.settle_steps, actions.shape[-1]), actions.dtype)
    settled, (_, _, settle_hits) = jax.lax.scan(control_step, data, settle_ctrl)
    end, (qpos, qvel, gait_hits) = jax.lax.scan(control_step, settled, actions)
    qpos = jnp.concatenate([settled.qpos[None], qpos])
    qvel = jnp.concatenate([settled.qvel[None], qvel])
    hit = jnp.any(settle_hits) | jnp.any(gait_hits)
    result = summarise(qpos, qvel, actions, hit, world.torso_min_height)
    end = jax.tree_util.tree_map(lambda new, old: jnp.where(result.nan, old, new), end, data)
    return end, result


class _MjxBackend:
    """Holds the device model and the jitted (single and vmapped) behaviour functions.

    Everything the behaviour functions take is committed to one device (:meth:`put`): jit
    compiles again for an argument that is merely uncommitted (a fresh ``jnp`` array, a reset,
    a restored state), and an MJX behaviour takes tens of seconds to compile.
    """

    def __init__(self, scene: Scene, world: WorldConfig, controller: ControllerConfig) -> None:
        self.mj_model = scene.model
        self.placement = first_device()
        self.model = self.put(mjx.put_model(scene.model))
        fn = partial(
            execute_behaviour,
            obstacles=scene.obstacle_geoms,
            timing=BehaviourTiming.from_config(world),
            world=world,
            controller=controller,
        )
        self.execute = jax.jit(fn)
        self.execute_batch = jax.jit(jax.vmap(fn, in_axes=(None, 0, 0)))

    def put(self, tree: Any) -> Any:
        """``tree`` committed to the backend's device."""
        return jax.device_put(tree, self.placement)

    def params(self, params: Params) -> Array:
        """Genotypes as committed float32 (..., 36)."""
        return self.put(jnp.asarray(params, jnp.float32))

    def reset_data(self) -> mjx.Data:
        """Data at the model's initial pose (origin, at rest), time kept float32."""
        d = mujoco.MjData(self.mj_model)
        mujoco.mj_forward(self.mj_model, d)
        data = mjx.put_data(self.mj_model, d)
        return self.put(data.replace(time=jnp.asarray(data.time, jnp.float32)))


def data_state(data: mjx.Data) -> dict[str, np.ndarray]:
    """The leaves of an MJX data pytree as numpy arrays, by their path (``qpos``, ``_impl__contact__dist``).

    Leaves of size zero (``act`` of a model without actuator states, ``mocap_pos`` of one
    without mocap bodies) are left out: orbax saves no array of size zero, and they hold no data.
    """
    return {name: np.asarray(leaf) for name, leaf in _named_leaves(data)}


def data_from_state(state: dict[str, np.ndarray], like: mjx.Data) -> mjx.Data:
    """The MJX data of :func:`data_state` ``state``: its arrays in the pytree of ``like`` (size-zero leaves from ``like``).

    Raises:
        ValueError: ``state`` names other leaves than ``like`` holds (another model or MJX version).
    """
    expected = {name for name, _ in _named_leaves(like)}  # names only: no copy of the data to the host
    if set(state) != expected:
        raise ValueError(f"the saved MJX data does not fit this model: missing {sorted(expected - set(state))}, "
                         f"unexpected {sorted(set(state) - expected)}")
    return jax.tree_util.tree_map_with_path(lambda path, leaf: state.get(_leaf_name(path), leaf), like)


def _named_leaves(data: mjx.Data) -> list[tuple[str, Any]]:
    """(name, leaf) of every leaf of size > 0 of ``data``."""
    return [(_leaf_name(path), leaf) for path, leaf in jax.tree_util.tree_flatten_with_path(data)[0] if np.size(leaf)]


def _leaf_name(path: tuple[Any, ...]) -> str:
    """``_impl__contact__dist``: no dots, which orbax uses to join the names of a saved tree."""
    return "__".join(str(getattr(k, "name", getattr(k, "key", getattr(k, "idx", k)))) for k in path)


class MjxWorld:
    """A :class:`~rfqd_jax.world.base.World` for one robot on MJX (sequential loop)."""

    def __init__(self, scene: Scene, world: WorldConfig, controller: ControllerConfig) -> None:
        self._backend = _MjxBackend(scene, world, controller)
        self.reset()

    @property
    def pose(self) -> Array:
        """World pose (3,) of the torso."""
        return pose_from_qpos(self._data.qpos)

    def reset(self) -> None:
        """Back to the initial pose at the origin, at rest."""
        self._data = self._backend.reset_data()

    def execute(self, params: Params) -> BehaviourResult:
        """Settle at the neutral stance, then run the gait of ``params`` (36,)."""
        self._data, result = self._backend.execute(self._backend.model, self._data, self._backend.params(params))
        return result

    def get_state(self) -> dict[str, Any]:
        """The MJX data as :func:`data_state` arrays."""
        return {"mjx_data": data_state(self._data)}

    def set_state(self, saved: dict[str, Any]) -> None:
        """Restore :meth:`get_state`."""
        self._data = self._backend.put(data_from_state(saved["mjx_data"], self._data))


class MjxBatchWorld:
    """Many robots at once on MJX: vmapped behaviours from resets or from given states."""

    def __init__(self, scene: Scene, world: WorldConfig, controller: ControllerConfig) -> None:
        self._backend = _MjxBackend(scene, world, controller)

    def reset_batch(self, batch_size: int) -> mjx.Data:
        """``batch_size`` copies of the reset data (leading batch axis)."""
        data = self._backend.reset_data()
        return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch_size,) + x.shape), data)

    def execute_batch(self, data: mjx.Data, params: Params) -> tuple[mjx.Data, BehaviourResult]:
        """Run one behaviour per robot: ``data`` batched (B, ...), ``params`` (B, 36)."""
        return self._backend.execute_batch(self._backend.model, self._backend.put(data), self._backend.params(params))

    def evaluate_from_reset(self, params: Params) -> BehaviourResult:
        """Each of ``params`` (B, 36) executed from the reset pose (classic episodic QD)."""
        _, result = self.execute_batch(self.reset_batch(params.shape[0]), params)
        return result
