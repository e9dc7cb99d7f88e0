"""The `World` interface: execute ONE behaviour from wherever the robot is now.

A simulator backend and, later, a real robot implement the same small protocol. The
reset-free loop only ever calls :meth:`World.execute`, reads :attr:`World.pose`, and
(for the baselines' emulated manual resets) :meth:`World.reset`.
"""

from __future__ import annotations

from typing import Any, Protocol

import flax.struct
import jax.numpy as jnp

from rfqd_jax.types import Array, Params

PATH_POINTS = 12
"""Torso positions a :class:`BehaviourResult` keeps of its gait for plots: enough to draw a
curved or turning path (one every 0.27 s of the default 3 s gait), few enough for one log column."""


@flax.struct.dataclass
class Trajectory:
    """What the dynamics model learns from, sampled at the control rate during the gait.

    Attributes:
        states: (T + 1, 46) model states (layout in :mod:`rfqd_jax.state`), gait start to end.
        poses: (T + 1, 3) torso pose in the start frame (starts at (0, 0, 0)).
        actions: (T, 18) joint targets applied between consecutive states.
    """

    states: Array
    poses: Array
    actions: Array


@flax.struct.dataclass
class BehaviourResult:
    """Outcome of one executed behaviour (a leading batch axis where vmapped).

    Attributes:
        trajectory: the gait's control-rate trajectory.
        start_pose: (3,) world pose (x, y, yaw) at the start of the gait.
        end_pose: (3,) world pose at the end of the behaviour.
        path: (:data:`PATH_POINTS`, 2) world torso (x, y) at evenly spaced control steps of the
            gait; the first is ``start_pose[:2]``, the last ``end_pose[:2]``.
        local_end_pose: (3,) end pose in the start frame (x, y, yaw change).
        descriptor: (2,) final displacement in the start frame.
        fitness: () omni-directional fitness in [-pi, 0].
        collided: () the robot touched an obstacle or a wall.
        fell: () the torso went below the minimum height or turned over.
        nan: () the simulator produced a non-finite state.
    """

    trajectory: Trajectory
    start_pose: Array
    end_pose: Array
    path: Array
    local_end_pose: Array
    descriptor: Array
    fitness: Array
    collided: Array
    fell: Array
    nan: Array

    @property
    def valid(self) -> Array:
        """Whether the evaluation may enter an archive: no collision, no NaN, no fall."""
        return ~(self.collided | self.nan | self.fell)


class World(Protocol):
    """What the reset-free loop needs from a robot, simulated or real."""

    @property
    def pose(self) -> Array:
        """Current world pose (3,) = (x, y, yaw) of the torso."""
        ...

    def execute(self, params: Params) -> BehaviourResult:
        """Settle to the neutral stance, run the gait of ``params`` (36,), return the outcome."""
        ...

    def reset(self) -> None:
        """Put the robot back at its initial pose (a manual reset: baselines only)."""
        ...

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue bit-for-bit after a restart (numpy arrays)."""
        ...

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_state` returned."""
        ...


MAX_STATE_VALUE = 1e10
"""The largest magnitude of a physical state value (MuJoCo's ``mjMAXVAL``: beyond it MuJoCo calls
the simulation unstable): qpos and qvel of a hexapod on the ground are many orders below it."""


def non_finite(*arrays: Array) -> Array:
    """() True if any of the arrays holds a NaN, an infinity or a magnitude beyond :data:`MAX_STATE_VALUE`.

    Decided from the values alone (reduced over all axes), so every backend flags a diverged
    simulation the same way, however many came before it.
    """
    return jnp.any(jnp.stack([~jnp.all(jnp.isfinite(a) & (jnp.abs(a) <= MAX_STATE_VALUE)) for a in arrays]))
