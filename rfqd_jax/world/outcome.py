"""Turn a simulated gait (qpos/qvel at the control rate) into a :class:`BehaviourResult`.

Both simulator backends call the same jitted function, so descriptors, fitness and the
model's training trajectory are computed identically whichever backend ran the physics.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax import state, task
from rfqd_jax.types import Array
from rfqd_jax.world.base import PATH_POINTS, BehaviourResult, Trajectory, non_finite


def summarise(
    qpos: Array, qvel: Array, actions: Array, collided: Array, torso_min_height: float
) -> BehaviourResult:
    """Outcome of one gait.

    Args:
        qpos: (T + 1, 25) MuJoCo positions at the gait start and after each control step.
        qvel: (T + 1, 24) matching velocities.
        actions: (T, 18) joint targets applied.
        collided: () whether any obstacle contact penetrated during the behaviour.
        torso_min_height: torso heights below this count as a fall.

    Returns:
        The behaviour's result; ``nan`` is set when any state or joint target is non-finite (or beyond
        :data:`~rfqd_jax.world.base.MAX_STATE_VALUE`), and then every pose, state, descriptor
        and fitness is NaN; ``fell`` when the torso dropped below ``torso_min_height`` or its
        up-axis pointed downwards.
    """
    # non-finite joint targets too: MuJoCo zeroes a non-finite control, so the states stay finite
    nan = non_finite(qpos, qvel, actions)
    # A diverged simulation's values are noise (finite ones too, e.g. an end pose 1e22 m away):
    # every state-derived output is NaN, so no counter, reset rule, archive or replay buffer
    # takes one of them for a place the robot reached.
    qpos = jnp.where(nan, jnp.nan, qpos)
    qvel = jnp.where(nan, jnp.nan, qvel)
    poses = state.pose_from_qpos(qpos)
    start_pose, end_pose = poses[0], poses[-1]
    path_steps = np.linspace(0, poses.shape[0] - 1, PATH_POINTS).round().astype(int)  # static: first and last included
    local = state.relative_pose(start_pose, poses)
    states = state.model_state(qpos, qvel)
    up_z = states[:, state.UP][:, 2]
    fell = (jnp.min(qpos[:, 2]) < torso_min_height) | (jnp.min(up_z) < 0.0)
    return BehaviourResult(
        trajectory=Trajectory(states=states, poses=local, actions=actions),
        start_pose=start_pose,
        end_pose=end_pose,
        path=poses[path_steps, :2],
        local_end_pose=local[-1],
        descriptor=task.descriptor(local[-1]),
        fitness=task.fitness(local[-1]),
        collided=jnp.asarray(collided, bool),
        fell=fell & ~nan,
        nan=nan,
    )


summarise_jit = jax.jit(summarise, static_argnames="torso_min_height")
