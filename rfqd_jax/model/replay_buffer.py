"""Fixed-capacity ring buffer of model transitions, and their construction from trajectories.

A transition spans one model step of ``n`` control steps (``ModelConfig.model_step``).
For window ``k`` of a :class:`~rfqd_jax.world.base.Trajectory` (control steps
``t0 = k n`` to ``t1 = t0 + n``), with layouts from :mod:`rfqd_jax.state`:

=========  ============  =====================================================
array      shape         meaning
=========  ============  =====================================================
input      (46 + 18 n,)  ``[states[t0] (46), actions[t0], ..., actions[t1 - 1]]``
                         (actions in time order, 18 each)
target     (49,)         ``[relative_pose(poses[t0], poses[t1]) (3),
                         states[t1] - states[t0] (46)]``: the pose increment is
                         in the torso heading frame at the window start
=========  ============  =====================================================

A trajectory of ``T`` control steps yields ``T // n`` transitions; when ``n`` does not
divide ``T`` the last ``T % n`` control steps are dropped. A trajectory holding any
non-finite value is rejected whole (an unstable simulation makes its finite states
suspect too): its transitions are counted in ``num_rejected`` and never stored.

The buffer keeps the last ``capacity`` accepted transitions. Each slot remembers the
insertion index of its transition (0, 1, ... over accepted transitions), which fixes
the hold-out split for good (:func:`holdout_mask`). All shapes are fixed, so nothing
recompiles as the buffer fills.
"""

from __future__ import annotations

from functools import partial

import flax.struct
import jax
import jax.numpy as jnp

from rfqd_jax.state import ACTION_DIM, DELTA_DIM, STATE_DIM, relative_pose
from rfqd_jax.types import Array
from rfqd_jax.world.base import Trajectory

# 2**32 / golden ratio: Fibonacci hashing spreads consecutive indices evenly over [0, 2**32).
_FIBONACCI = 2654435769


def input_dim(model_step: int) -> int:
    """Width of a model input: 46 state features plus ``model_step`` actions of 18."""
    return STATE_DIM + ACTION_DIM * model_step


@flax.struct.dataclass
class ReplayBuffer:
    """Ring buffer of transitions (layout in the module docstring).

    Attributes:
        inputs: (capacity, 46 + 18 n) float32 model inputs.
        targets: (capacity, 49) float32 model targets.
        valid: (capacity,) bool, the slot holds a transition.
        insertion_index: (capacity,) int32 insertion index of the slot's transition (-1 if empty).
        count: () int32 number of transitions accepted so far (next insertion index).
        num_rejected: () int32 number of transitions rejected as non-finite.
    """

    inputs: Array
    targets: Array
    valid: Array
    insertion_index: Array
    count: Array
    num_rejected: Array

    @property
    def capacity(self) -> int:
        """Number of slots."""
        return self.inputs.shape[0]

    @property
    def model_step(self) -> int:
        """Control steps per transition, read off the input width."""
        return (self.inputs.shape[1] - STATE_DIM) // ACTION_DIM


def init_buffer(capacity: int, model_step: int) -> ReplayBuffer:
    """Empty buffer of ``capacity`` transitions of ``model_step`` control steps each."""
    return ReplayBuffer(
        inputs=jnp.zeros((capacity, input_dim(model_step)), jnp.float32),
        targets=jnp.zeros((capacity, DELTA_DIM), jnp.float32),
        valid=jnp.zeros((capacity,), bool),
        insertion_index=jnp.full((capacity,), -1, jnp.int32),
        count=jnp.zeros((), jnp.int32),
        num_rejected=jnp.zeros((), jnp.int32),
    )


def transitions(trajectory: Trajectory, model_step: int) -> tuple[Array, Array]:
    """Model inputs (K, 46 + 18 n) and targets (K, 49), K = T // n, of one trajectory.

    Args:
        trajectory: states (T + 1, 46), poses (T + 1, 3), actions (T, 18).
        model_step: control steps n per transition.
    """
    n = model_step
    num = trajectory.actions.shape[0] // n
    starts = jnp.arange(num) * n
    states0, states1 = trajectory.states[starts], trajectory.states[starts + n]
    poses0, poses1 = trajectory.poses[starts], trajectory.poses[starts + n]
    actions = trajectory.actions[: num * n].reshape(num, n * ACTION_DIM)
    inputs = jnp.concatenate([states0, actions], axis=-1)
    targets = jnp.concatenate([relative_pose(poses0, poses1), states1 - states0], axis=-1)
    return inputs.astype(jnp.float32), targets.astype(jnp.float32)


@partial(jax.jit, static_argnames="model_step", donate_argnums=0)
def add_trajectories(buffer: ReplayBuffer, trajectories: Trajectory, model_step: int) -> ReplayBuffer:
    """Add the transitions of M trajectories (leading axis M on every field).

    A trajectory with any non-finite value is rejected whole and counted in
    ``num_rejected``. Accepted transitions get consecutive insertion indices in
    trajectory then time order; when more arrive than fit, the oldest are overwritten.

    Args:
        buffer: the buffer; its input width must match ``model_step``.
        trajectories: states (M, T + 1, 46), poses (M, T + 1, 3), actions (M, T, 18).
        model_step: control steps n per transition.

    Returns:
        The updated buffer.
    """
    if buffer.inputs.shape[1] != input_dim(model_step):
        raise ValueError(
            f"buffer holds inputs of width {buffer.inputs.shape[1]}, model_step {model_step} needs "
            f"{input_dim(model_step)}"
        )
    inputs, targets = jax.vmap(transitions, in_axes=(0, None))(trajectories, model_step)  # (M, K, .)
    finite = jax.vmap(
        lambda t: jnp.all(jnp.isfinite(t.states)) & jnp.all(jnp.isfinite(t.poses)) & jnp.all(jnp.isfinite(t.actions))
    )(trajectories)
    num_traj, per_traj = inputs.shape[:2]
    inputs = inputs.reshape(num_traj * per_traj, -1)
    targets = targets.reshape(num_traj * per_traj, -1)
    accept = jnp.repeat(finite, per_traj)
    position = buffer.count + jnp.cumsum(accept.astype(jnp.int32)) - 1  # insertion index if accepted
    new_count = buffer.count + jnp.sum(accept.astype(jnp.int32))
    capacity = buffer.capacity
    keep = accept & (position >= new_count - capacity)  # survives this very call
    slot = jnp.where(keep, position % capacity, capacity)  # capacity = out of bounds: dropped
    return ReplayBuffer(
        inputs=buffer.inputs.at[slot].set(inputs, mode="drop"),
        targets=buffer.targets.at[slot].set(targets, mode="drop"),
        valid=buffer.valid.at[slot].set(True, mode="drop"),
        insertion_index=buffer.insertion_index.at[slot].set(position, mode="drop"),
        count=new_count,
        num_rejected=buffer.num_rejected + jnp.sum((~accept).astype(jnp.int32)),
    )


@partial(jax.jit, static_argnames="model_step", donate_argnums=0)
def add_trajectory(buffer: ReplayBuffer, trajectory: Trajectory, model_step: int) -> ReplayBuffer:
    """Add the ``T // n`` transitions of one trajectory (no leading axis); see :func:`add_trajectories`."""
    return add_trajectories(buffer, jax.tree.map(lambda x: x[None], trajectory), model_step)


def holdout_mask(buffer: ReplayBuffer, fraction: float) -> Array:
    """(capacity,) bool: valid slots whose transition belongs to the hold-out set.

    Membership is a fixed function of the insertion index (Fibonacci hashing: the
    fractional part of ``index / golden ratio`` below ``fraction``), so a transition never
    moves between training and hold-out as the buffer grows, and any run of consecutive
    insertions holds very nearly ``fraction`` of hold-out transitions.
    """
    hashed = buffer.insertion_index.astype(jnp.uint32) * jnp.uint32(_FIBONACCI)
    threshold = jnp.uint32(min(int(fraction * 2**32), 2**32 - 1))
    return buffer.valid & (hashed < threshold)


def train_mask(buffer: ReplayBuffer, fraction: float) -> Array:
    """(capacity,) bool: valid slots outside the hold-out set."""
    return buffer.valid & ~holdout_mask(buffer, fraction)
