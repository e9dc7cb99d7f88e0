"""Omni-directional locomotion task (Cully et al. 2013), measured in the start frame.

With x forward and y left in the frame of the robot at the start of a behaviour, the
descriptor is the final displacement ``(x, y)``; the fitness asks the robot to end tangent
to the circular arc that leaves the start pose along its heading and passes through the
end point: desired yaw = ``wrap(2 * atan2(y, x))``, fitness = ``-|wrap(yaw - desired)|``
in ``[-pi, 0]``.
"""

from __future__ import annotations

import jax.numpy as jnp

from rfqd_jax.state import relative_pose, wrap_angle
from rfqd_jax.types import Array, Descriptor, Fitness


def descriptor(final_pose: Array) -> Descriptor:
    """Descriptor (..., 2): final (x, y) of a start-frame pose (..., 3)."""
    return final_pose[..., :2]


def fitness(final_pose: Array) -> Fitness:
    """Fitness (...,) in [-pi, 0] of a start-frame final pose (..., 3)."""
    x, y, yaw = final_pose[..., 0], final_pose[..., 1], final_pose[..., 2]
    desired = wrap_angle(2.0 * jnp.arctan2(y, x))
    return -jnp.abs(wrap_angle(yaw - desired))


def evaluate(start_pose: Array, end_pose: Array) -> tuple[Descriptor, Fitness, Array]:
    """Descriptor, fitness and start-frame end pose from two world poses (..., 3)."""
    local = relative_pose(start_pose, end_pose)
    return descriptor(local), fitness(local), local
