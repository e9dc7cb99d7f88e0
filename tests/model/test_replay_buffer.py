"""Replay buffer: transitions from a hand-made trajectory, ring wrap-around, rejection, hold-out."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.model.replay_buffer import (
    add_trajectories,
    add_trajectory,
    holdout_mask,
    init_buffer,
    input_dim,
    train_mask,
    transitions,
)
from rfqd_jax.world.base import Trajectory

HALF_PI = np.pi / 2


def hand_trajectory() -> Trajectory:
    """T = 5: drive forward, strafe (in the world), turn, drive, turn; quadratic states, counting actions."""
    poses = np.array(
        [[0, 0, 0], [1, 0, HALF_PI], [1, 1, HALF_PI], [1, 1, np.pi], [0, 1, np.pi], [0, 1, -HALF_PI]], np.float32
    )
    t = np.arange(6, dtype=np.float32)[:, None]
    states = t**2 + np.arange(46, dtype=np.float32)[None] * 0.01  # states[t] - states[s] = t^2 - s^2
    actions = 100 * t[:5] + np.arange(18, dtype=np.float32)[None]
    return Trajectory(states=jnp.asarray(states), poses=jnp.asarray(poses), actions=jnp.asarray(actions))


def random_trajectories(num: int, steps: int, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    return Trajectory(
        states=jnp.asarray(rng.normal(size=(num, steps + 1, 46)), jnp.float32),
        poses=jnp.asarray(rng.normal(size=(num, steps + 1, 3)), jnp.float32),
        actions=jnp.asarray(rng.normal(size=(num, steps, 18)), jnp.float32),
    )


def test_transitions_one_control_step():
    traj = hand_trajectory()
    inputs, targets = transitions(traj, 1)
    assert inputs.shape == (5, 64) and targets.shape == (5, 49)
    # pose increments worked out by hand in the heading frame at each step start
    expected_pose = np.array([[1, 0, HALF_PI], [1, 0, 0], [0, 0, HALF_PI], [1, 0, 0], [0, 0, HALF_PI]])
    np.testing.assert_allclose(targets[:, :3], expected_pose, atol=1e-6)
    for k in range(5):
        np.testing.assert_allclose(targets[k, 3:], np.full(46, 2 * k + 1.0), atol=1e-5)
        np.testing.assert_allclose(inputs[k, :46], traj.states[k])
        np.testing.assert_allclose(inputs[k, 46:], 100 * k + np.arange(18))


def test_transitions_two_control_steps_drop_tail():
    traj = hand_trajectory()
    inputs, targets = transitions(traj, 2)
    assert inputs.shape == (2, 46 + 36) and targets.shape == (2, 49)  # T = 5: the 5th step is dropped
    # window 0: (0,0,0) -> (1,1,pi/2); window 1: (1,1,pi/2) -> (0,1,pi), world (-1, 0) is heading-frame left
    np.testing.assert_allclose(targets[:, :3], [[1, 1, HALF_PI], [0, 1, HALF_PI]], atol=1e-6)
    np.testing.assert_allclose(targets[0, 3:], np.full(46, 4.0), atol=1e-5)  # 2^2 - 0^2
    np.testing.assert_allclose(targets[1, 3:], np.full(46, 12.0), atol=1e-5)  # 4^2 - 2^2
    np.testing.assert_allclose(inputs[1, :46], traj.states[2])
    np.testing.assert_allclose(inputs[1, 46:64], 200 + np.arange(18))  # actions[2] then actions[3]
    np.testing.assert_allclose(inputs[1, 64:], 300 + np.arange(18))


def test_add_trajectory_stores_transitions():
    traj = hand_trajectory()
    buffer = add_trajectory(init_buffer(10, 2), traj, 2)
    inputs, targets = transitions(traj, 2)
    assert int(buffer.count) == 2 and int(buffer.num_rejected) == 0
    np.testing.assert_array_equal(buffer.valid, [True, True] + [False] * 8)
    np.testing.assert_array_equal(buffer.insertion_index[:3], [0, 1, -1])
    np.testing.assert_allclose(buffer.inputs[:2], inputs)
    np.testing.assert_allclose(buffer.targets[:2], targets)
    assert buffer.model_step == 2 and buffer.capacity == 10
    with pytest.raises(ValueError, match="model_step"):
        add_trajectory(buffer, traj, 1)


def test_ring_wrap_around_sequential_equals_batched():
    trajs = random_trajectories(3, 3)
    sequential = init_buffer(7, 1)
    for i in range(3):
        sequential = add_trajectory(sequential, jax.tree.map(lambda x: x[i], trajs), 1)
    batched = add_trajectories(init_buffer(7, 1), trajs, 1)
    all_inputs = np.concatenate([transitions(jax.tree.map(lambda x: x[i], trajs), 1)[0] for i in range(3)])
    for buffer in (sequential, batched):
        assert int(buffer.count) == 9
        np.testing.assert_array_equal(buffer.insertion_index, [7, 8, 2, 3, 4, 5, 6])
        np.testing.assert_allclose(buffer.inputs, all_inputs[np.array([7, 8, 2, 3, 4, 5, 6])])
        assert bool(buffer.valid.all())


def test_overflow_within_one_call_keeps_newest():
    trajs = random_trajectories(3, 3, seed=1)
    buffer = add_trajectories(init_buffer(4, 1), trajs, 1)
    all_targets = np.concatenate([transitions(jax.tree.map(lambda x: x[i], trajs), 1)[1] for i in range(3)])
    np.testing.assert_array_equal(buffer.insertion_index, [8, 5, 6, 7])
    np.testing.assert_allclose(buffer.targets, all_targets[np.array([8, 5, 6, 7])], rtol=1e-6, atol=1e-6)


def test_non_finite_trajectories_rejected_and_counted():
    trajs = random_trajectories(4, 3, seed=2)
    trajs = trajs.replace(
        states=trajs.states.at[1, 2, 5].set(jnp.nan), actions=trajs.actions.at[3, 0, 0].set(jnp.inf)
    )
    buffer = add_trajectories(init_buffer(20, 1), trajs, 1)
    assert int(buffer.count) == 6 and int(buffer.num_rejected) == 6
    kept = np.concatenate([transitions(jax.tree.map(lambda x: x[i], trajs), 1)[0] for i in (0, 2)])
    np.testing.assert_allclose(buffer.inputs[:6], kept)
    assert int(buffer.valid.sum()) == 6
    assert bool(jnp.all(jnp.isfinite(buffer.inputs))) and bool(jnp.all(jnp.isfinite(buffer.targets)))
    nan_pose = jax.tree.map(lambda x: x[0], trajs).replace(poses=trajs.poses[0].at[-1, 2].set(jnp.nan))
    buffer = add_trajectory(buffer, nan_pose, 1)
    assert int(buffer.count) == 6 and int(buffer.num_rejected) == 9


def test_holdout_is_fixed_by_insertion_index():
    assert input_dim(1) == 64 and input_dim(3) == 100
    buffer = add_trajectories(init_buffer(1000, 1), random_trajectories(20, 30, seed=3), 1)  # 600
    hold = holdout_mask(buffer, 0.1)
    np.testing.assert_array_equal(hold | train_mask(buffer, 0.1), buffer.valid)
    assert not bool(jnp.any(hold & train_mask(buffer, 0.1)))
    assert abs(float(hold.sum()) / 600 - 0.1) < 0.005
    held_before = set(np.asarray(buffer.insertion_index)[np.asarray(hold)])
    buffer = add_trajectories(buffer, random_trajectories(30, 30, seed=4), 1)  # 1500: wraps around
    hold = holdout_mask(buffer, 0.1)
    assert abs(float(hold.sum()) / 1000 - 0.1) < 0.005
    index = np.asarray(buffer.insertion_index)
    held_after = set(index[np.asarray(hold)])
    survivors = set(index) & set(range(600))
    assert held_after & survivors == held_before & survivors
    # every trajectory contributes to both sets
    per_traj = np.bincount(index[np.asarray(hold)] // 30, minlength=50)
    assert per_traj[index.min() // 30 + 1 :].min() >= 1
