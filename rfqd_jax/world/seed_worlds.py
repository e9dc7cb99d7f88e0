"""S robots, one per seed, each in its own scene: the worlds of batched replications.

:class:`SeedWorlds` is what the runner steps. ``mujoco`` is
:class:`~rfqd_jax.world.mujoco_world.MujocoSeedWorlds` (all S behaviours in one C rollout call
on a pool of threads); ``mjx`` executes the S behaviours as one vmapped call of
:func:`~rfqd_jax.world.mjx_world.execute_behaviour` from per-seed ``mjx.Data`` (the point on
an accelerator); :class:`WorldList` makes any S one-robot :class:`~rfqd_jax.world.base.World`
(a real robot, a custom world) the S robots of a runner. Each seed has its own arena (column
layouts are seeded), hence its own scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from rfqd_jax import arenas
from rfqd_jax.config import Config, ControllerConfig, WorldConfig
from rfqd_jax.seed_axis import stack_trees, where_seeds
from rfqd_jax.sharding import shard_by_axes, shard_leading
from rfqd_jax.state import pose_from_qpos
from rfqd_jax.types import Array
from rfqd_jax.world.base import BehaviourResult, World
from rfqd_jax.world.mjx_world import _MjxBackend, data_from_state, data_state, execute_behaviour
from rfqd_jax.world.mujoco_world import MujocoSeedWorlds
from rfqd_jax.world.quiet_mjx import mjx
from rfqd_jax.world.scene import Scene, build_scene
from rfqd_jax.world.timing import BehaviourTiming

__all__ = ["MjxSeedWorlds", "MujocoSeedWorlds", "SeedWorlds", "WorldList", "make_seed_worlds"]

_poses = jax.jit(pose_from_qpos)


class SeedWorlds(Protocol):
    """S robots, one per seed, each in its own scene."""

    def poses(self) -> Array:
        """(S, 3) world poses of the torsos."""
        ...

    def execute(self, params: Array) -> BehaviourResult:
        """Run the behaviour ``params[s]`` (S, 36) on robot s from where it stands; results (S, ...)."""
        ...

    def reset(self, mask: np.ndarray) -> None:
        """Put the robots where ``mask`` (S,) is True back at their initial pose."""
        ...

    def get_state(self) -> dict[str, Any]:
        """Every robot's simulator state (numpy arrays with a leading seed axis)."""
        ...

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_state` returned; each robot continues bit for bit."""
        ...


class WorldList:
    """S one-robot :class:`~rfqd_jax.world.base.World` as S robots: each executes its row of the
    parameters in turn (a real robot, or a custom world such as ``examples/custom_world.py``)."""

    def __init__(self, worlds: Sequence[World]) -> None:
        self.worlds = list(worlds)

    def poses(self) -> Array:
        """(S, 3) world poses of the torsos."""
        return jnp.stack([w.pose for w in self.worlds])

    def execute(self, params: Array) -> BehaviourResult:
        """Each world runs its row of ``params`` (S, 36); results stacked (S, ...)."""
        return stack_trees([w.execute(p) for w, p in zip(self.worlds, params)])

    def reset(self, mask: np.ndarray) -> None:
        """Reset the worlds where ``mask`` (S,) is True."""
        for world, chosen in zip(self.worlds, np.asarray(mask, bool)):
            if chosen:
                world.reset()

    def get_state(self) -> dict[str, Any]:
        """The worlds' states, each leaf stacked on a leading axis (S, ...)."""
        states = [w.get_state() for w in self.worlds]
        return jax.tree_util.tree_map(lambda *leaves: np.stack([np.asarray(x) for x in leaves]), *states)

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`, world by world (row s of every leaf to world s)."""
        for s, world in enumerate(self.worlds):
            world.set_state(jax.tree_util.tree_map(lambda leaf: np.asarray(leaf)[s], state))


def _stack_models(models: list[mjx.Model]) -> tuple[mjx.Model, Any]:
    """One model whose leaves that differ between seeds get a leading seed axis.

    Returns:
        The model and its ``vmap`` in_axes (0 on the stacked leaves, None elsewhere). With
        one shared scene nothing is stacked and the vmapped behaviour is exactly
        ``MjxBatchWorld.execute_batch``.
    """
    flat = [jax.tree_util.tree_flatten(m) for m in models]
    treedef = flat[0][1]
    if any(t != treedef for _, t in flat):
        raise ValueError("the seeds' scenes differ in structure (not only in column positions)")
    leaves, axes = [], []
    for per_seed in zip(*(f for f, _ in flat)):
        shared = all(np.array_equal(np.asarray(per_seed[0]), np.asarray(x)) for x in per_seed[1:])
        leaves.append(per_seed[0] if shared else jnp.stack(per_seed))
        axes.append(None if shared else 0)
    return jax.tree_util.tree_unflatten(treedef, leaves), jax.tree_util.tree_unflatten(treedef, axes)


class MjxSeedWorlds:
    """S robots on MJX, one vmapped behaviour call for all; each seed's data and scene its own.

    Seeds whose arenas differ (seeded column layouts) differ only in geom positions, so
    those leaves of the model carry the seed axis and the rest is shared. On a ``mesh`` the
    seed-axis leaves and the data are split over its devices, the shared leaves replicated.
    """

    def __init__(
        self, scenes: list[Scene], world: WorldConfig, controller: ControllerConfig, mesh: Mesh | None = None
    ) -> None:
        obstacles = scenes[0].obstacle_geoms
        if any(not np.array_equal(s.obstacle_geoms, obstacles) for s in scenes):
            raise ValueError("the seeds' scenes have different obstacle geoms")
        backends = [_MjxBackend(scene, world, controller) for scene in scenes]
        self._model, model_axes = _stack_models([b.model for b in backends])
        self._reset_data = stack_trees([b.reset_data() for b in backends])
        if mesh is not None:
            self._model = shard_by_axes(self._model, model_axes, mesh)
            self._reset_data = shard_leading(self._reset_data, mesh)
        self.data = self._reset_data
        behaviour = partial(
            execute_behaviour,
            obstacles=obstacles,
            timing=BehaviourTiming.from_config(world),
            world=world,
            controller=controller,
        )
        self._execute = jax.jit(jax.vmap(behaviour, in_axes=(model_axes, 0, 0)))
        self._params_placement = self._reset_data.qpos.sharding

    def poses(self) -> Array:
        """(S, 3) world poses of the torsos."""
        return _poses(self.data.qpos)

    def execute(self, params: Array) -> BehaviourResult:
        """One vmapped behaviour per seed from its current data; ``params`` (S, 36)."""
        params = jax.device_put(jnp.asarray(params, jnp.float32), self._params_placement)  # committed, as the data
        self.data, result = self._execute(self._model, self.data, params)
        return result

    def reset(self, mask: np.ndarray) -> None:
        """Replace the data of the seeds where ``mask`` (S,) is True by their reset data."""
        self.data = where_seeds(jnp.asarray(mask), self._reset_data, self.data)

    def get_state(self) -> dict[str, Any]:
        """The stacked MJX data as :func:`~rfqd_jax.world.mjx_world.data_state` arrays (leading seed axis)."""
        return {"mjx_data": data_state(self.data)}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`, each leaf placed like the reset data (split over the mesh)."""
        saved = data_from_state(state["mjx_data"], self._reset_data)
        self.data = jax.tree_util.tree_map(lambda leaf, ref: jax.device_put(np.asarray(leaf), ref.sharding), saved, self._reset_data)


def make_seed_worlds(config: Config, seed_arenas: list[arenas.Arena], mesh: Mesh | None = None) -> SeedWorlds:
    """The worlds of ``config.world.backend``, one scene per seed's arena (MJX: split over ``mesh``;
    MuJoCo C: on ``config.world.threads`` threads)."""
    scenes = [build_scene(config.world, config.arena, arenas.columns(a)) for a in seed_arenas]
    if config.world.backend == "mjx":
        return MjxSeedWorlds(scenes, config.world, config.controller, mesh)
    return MujocoSeedWorlds(scenes, config.world, config.controller)
