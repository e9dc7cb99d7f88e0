"""Vector layouts shared by the world, the dynamics model and the selection policy.

Every array that crosses a module boundary is described here, once.

Pose (``POSE_DIM = 3``): planar pose of the torso ``(x, y, yaw)`` in metres and
radians, either in the world frame or in the frame of the robot at the start of a
behaviour ("start frame": x forward, y left).

Model state (``STATE_DIM = 46``): what the dynamics model sees. It never contains
world x, y or yaw, so one model serves every robot pose:

==========  =====  ===============================================
slice       size   meaning
==========  =====  ===============================================
[0:1]       1      torso height z (m)
[1:4]       3      world up-axis expressed in the torso frame
[4:7]       3      torso linear velocity in the torso frame (m/s)
[7:10]      3      torso angular velocity in the torso frame (rad/s)
[10:28]     18     joint angles (rad), MJCF actuator order
[28:46]     18     joint velocities (rad/s)
==========  =====  ===============================================

Action (``ACTION_DIM = 18``): joint position targets at one control step (rad).

Model target (``DELTA_DIM = 49``): ``[pose increment (3), state increment (46)]``
for one model step, where the pose increment ``(dx, dy, dyaw)`` is expressed in
the torso heading frame at the beginning of the step. Integrating increments with
:func:`compose_pose` from ``(0, 0, 0)`` gives the start-frame trajectory.
"""

from __future__ import annotations

import jax.numpy as jnp

from rfqd_jax.types import Array

POSE_DIM = 3
STATE_DIM = 46
ACTION_DIM = 18
DELTA_DIM = POSE_DIM + STATE_DIM
NUM_JOINTS = 18

Z = slice(0, 1)
UP = slice(1, 4)
LIN_VEL = slice(4, 7)
ANG_VEL = slice(7, 10)
JOINT_POS = slice(10, 28)
JOINT_VEL = slice(28, 46)


def wrap_angle(angle: Array) -> Array:
    """Wrap angles to [-pi, pi)."""
    return (angle + jnp.pi) % (2.0 * jnp.pi) - jnp.pi


def quat_to_rotmat(quat: Array) -> Array:
    """Rotation matrix (..., 3, 3) of unit quaternions (..., 4) in MuJoCo's (w, x, y, z) order."""
    w, x, y, z = (quat[..., i] for i in range(4))
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_to_yaw(quat: Array) -> Array:
    """Heading (..., ) of the torso x-axis projected on the floor, from quaternions (..., 4)."""
    w, x, y, z = (quat[..., i] for i in range(4))
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def pose_from_qpos(qpos: Array) -> Array:
    """World pose (..., 3) = (x, y, yaw) from MuJoCo qpos (..., 25) of the free-floating hexapod."""
    return jnp.concatenate([qpos[..., 0:2], quat_to_yaw(qpos[..., 3:7])[..., None]], axis=-1)


def model_state(qpos: Array, qvel: Array) -> Array:
    """Model state (..., 46) from MuJoCo qpos (..., 25) and qvel (..., 24); see module table.

    MuJoCo's free joint stores linear velocity in the world frame and angular velocity
    in the body frame; both are returned in the torso frame.
    """
    rot = quat_to_rotmat(qpos[..., 3:7])  # body -> world
    rot_t = jnp.swapaxes(rot, -1, -2)
    up_body = rot_t[..., :, 2]
    lin_body = jnp.einsum("...ij,...j->...i", rot_t, qvel[..., 0:3])
    return jnp.concatenate(
        [qpos[..., 2:3], up_body, lin_body, qvel[..., 3:6], qpos[..., 7:25], qvel[..., 6:24]], axis=-1
    )


def compose_pose(pose: Array, increment: Array) -> Array:
    """Apply a local increment (..., 3) expressed in the frame of ``pose`` (..., 3)."""
    c, s = jnp.cos(pose[..., 2]), jnp.sin(pose[..., 2])
    dx, dy, dyaw = increment[..., 0], increment[..., 1], increment[..., 2]
    return jnp.stack(
        [pose[..., 0] + c * dx - s * dy, pose[..., 1] + s * dx + c * dy, wrap_angle(pose[..., 2] + dyaw)],
        axis=-1,
    )


def relative_pose(reference: Array, pose: Array) -> Array:
    """Pose (..., 3) of ``pose`` expressed in the frame of ``reference`` (both world poses)."""
    c, s = jnp.cos(reference[..., 2]), jnp.sin(reference[..., 2])
    dx, dy = pose[..., 0] - reference[..., 0], pose[..., 1] - reference[..., 1]
    return jnp.stack(
        [c * dx + s * dy, -s * dx + c * dy, wrap_angle(pose[..., 2] - reference[..., 2])], axis=-1
    )
