"""Worlds that execute one behaviour at a time: simulator backends behind one interface."""

from __future__ import annotations

import numpy as np

from rfqd_jax.config import Config
from rfqd_jax.world.base import BehaviourResult, Trajectory, World
from rfqd_jax.world.scene import Scene, build_scene

__all__ = ["BehaviourResult", "Scene", "Trajectory", "World", "build_scene", "make_world"]


def make_world(config: Config, columns: np.ndarray | None = None) -> World:
    """The sequential world of ``config.world.backend`` on the arena's scene."""
    scene = build_scene(config.world, config.arena, columns)
    if config.world.backend == "mjx":
        from rfqd_jax.world.mjx_world import MjxWorld

        return MjxWorld(scene, config.world, config.controller)
    from rfqd_jax.world.mujoco_world import MujocoWorld

    return MujocoWorld(scene, config.world, config.controller)
