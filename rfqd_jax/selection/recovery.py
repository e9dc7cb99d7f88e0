"""Recovery policy: bring the robot back into the safe region with behaviours it already knows.

When the robot is outside the safe region, Algorithm 1 halts discovery and greedily
picks, from the REAL archive, the single behaviour projected to improve safety the most.
The projection maps each archive entry's end pose in its start frame (measured in the
world, or predicted by the model: the caller chooses) through the robot's current pose.

"Greatest improvement in safety" is ``dist(s') - dist(s)``; ``dist(s)`` is the same for
every entry, so :func:`recover` maximises ``signed_distance(s')`` itself (same argmax,
and free of beta since epsilon is an increasing affine map of the distance).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from rfqd_jax.arenas import Arena, signed_distance
from rfqd_jax.state import compose_pose
from rfqd_jax.types import Array


@flax.struct.dataclass
class Recovery:
    """The chosen archive entry.

    Attributes:
        index: () archive slot of the entry.
        end_pose: (3,) its projected world end pose.
        end_distance: () signed distance to the unsafe set at its projected end position.
        improvement: () ``end_distance`` minus the signed distance at the robot now; a
            non-positive value means no stored behaviour is projected to help.
    """

    index: Array
    end_pose: Array
    end_distance: Array
    improvement: Array


@jax.jit
def recover(robot_pose: Array, local_end_poses: Array, filled: Array, arena: Arena) -> Recovery:
    """Pick the archive entry whose projected end position is farthest inside the safe region.

    Args:
        robot_pose: (3,) current world pose (x, y, yaw).
        local_end_poses: (A, 3) end pose of every archive entry in its start frame.
        filled: (A,) which archive slots hold an entry; at least one must (else index 0).
        arena: the safe region.
    """
    end_poses = compose_pose(robot_pose, local_end_poses)
    distances = signed_distance(arena, end_poses[:, :2])
    index = jnp.argmax(jnp.where(filled, distances, -jnp.inf))
    return Recovery(
        index=index,
        end_pose=end_poses[index],
        end_distance=distances[index],
        improvement=distances[index] - signed_distance(arena, robot_pose[:2]),
    )
