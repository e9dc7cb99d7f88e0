"""The World interface on both backends: outputs, state save/restore, NaN and collision flags."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from rfqd_jax.config import ArenaConfig, ControllerConfig, WorldConfig
from rfqd_jax.state import relative_pose
from rfqd_jax.world.base import PATH_POINTS
from rfqd_jax.world.mjx_world import MjxBatchWorld
from rfqd_jax.world.mujoco_world import MujocoWorld
from rfqd_jax.world.scene import build_scene
from tests.helpers import compile_count, still_params, tripod_params

# Measured on this CPU (2026-12-13): C vs MJX descriptors differ by ~1 mm (max 1.1 mm over 8 gaits).
BACKEND_TOLERANCE_M = 0.01


def _c_world(world: WorldConfig = WorldConfig(), arena: ArenaConfig = ArenaConfig(), columns=None) -> MujocoWorld:
    return MujocoWorld(build_scene(world, arena, columns), world, ControllerConfig())


def _random_params(n: int, seed: int = 0) -> np.ndarray:
    params = np.random.default_rng(seed).uniform(size=(n, 36)).astype(np.float32)
    params[0] = tripod_params()
    return params


def test_result_shapes_and_start_frame():
    world = _c_world()
    result = world.execute(jnp.asarray(tripod_params()))
    traj = result.trajectory
    assert traj.states.shape == (301, 46) and traj.poses.shape == (301, 3) and traj.actions.shape == (300, 18)
    np.testing.assert_allclose(np.asarray(traj.poses[0]), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(traj.poses[-1]), np.asarray(result.local_end_pose), atol=1e-6)
    np.testing.assert_allclose(np.asarray(world.pose), np.asarray(result.end_pose), atol=1e-5)
    # a second behaviour starts where the first ended, not at the origin
    second = world.execute(jnp.asarray(tripod_params()))
    assert np.linalg.norm(np.asarray(second.start_pose[:2] - result.end_pose[:2])) < 0.05
    assert np.linalg.norm(np.asarray(second.start_pose[:2])) > 0.3
    for r in (result, second):
        _assert_path_follows_the_trajectory(r)


def _assert_path_follows_the_trajectory(result) -> None:
    """The stored torso path runs exactly from the start to the end pose through the trajectory's
    poses at evenly spaced control steps (0, 27, 55, ..., 300 of the 3 s gait)."""
    path = np.asarray(result.path)
    assert path.shape == (PATH_POINTS, 2)
    np.testing.assert_array_equal(path[0], np.asarray(result.start_pose[:2]))
    np.testing.assert_array_equal(path[-1], np.asarray(result.end_pose[:2]))
    steps = np.linspace(0, 300, PATH_POINTS).round().astype(int)
    local = np.asarray(relative_pose(result.start_pose, jnp.concatenate([result.path, jnp.zeros((PATH_POINTS, 1))], -1)))
    np.testing.assert_allclose(local[:, :2], np.asarray(result.trajectory.poses)[steps, :2], atol=1e-5)
    chord = (path[-1] - path[0]) / np.linalg.norm(path[-1] - path[0])
    off_chord = np.abs(chord[0] * (path[:, 1] - path[0, 1]) - chord[1] * (path[:, 0] - path[0, 0]))
    assert off_chord.max() > 1e-3  # the torso sways: the path is no straight segment


def test_state_restore_continues_bit_for_bit():
    world = _c_world()
    world.execute(jnp.asarray(tripod_params()))
    saved = world.get_state()
    first = world.execute(jnp.asarray(_random_params(2)[1]))
    world.execute(jnp.asarray(tripod_params()))
    world.set_state(saved)
    again = world.execute(jnp.asarray(_random_params(2)[1]))
    np.testing.assert_array_equal(np.asarray(first.trajectory.states), np.asarray(again.trajectory.states))


def test_rollout_matches_stepping_one_control_step_at_a_time_bit_for_bit():
    """The fast path (one MuJoCo rollout call) and the stepped one (taken with an observer) agree exactly."""
    rolled, stepped = _c_world(), _c_world()
    frames = []
    for params in _random_params(3, seed=5):
        fast = rolled.execute(jnp.asarray(params))
        slow = stepped.execute(jnp.asarray(params), observer=lambda m, d: frames.append(d.time))
        np.testing.assert_array_equal(np.asarray(fast.trajectory.states), np.asarray(slow.trajectory.states))
        # the simulators are left in the same state (warm start included), so the next behaviour agrees too
        np.testing.assert_array_equal(rolled.get_state()["mujoco_state"], stepped.get_state()["mujoco_state"])
    assert len(frames) == 3 * 350  # the observer saw every control step of settle and gait


def test_unstable_physics_is_flagged_and_rolled_back():
    world = _c_world(WorldConfig(solver_iterations=1, ls_iterations=2))  # measured unstable for most gaits
    flagged = 0
    for params in _random_params(6, seed=3)[1:]:
        before = np.asarray(world.pose)
        result = world.execute(jnp.asarray(params))
        if bool(result.nan):
            flagged += 1
            assert not bool(result.valid)
            np.testing.assert_allclose(np.asarray(world.pose), before, atol=1e-6)
    assert flagged >= 1


def test_nan_params_are_flagged_on_the_c_backend():
    world = _c_world()
    before = np.asarray(world.pose)
    params = tripod_params()
    params[4] = np.nan
    result = world.execute(jnp.asarray(params))
    assert bool(result.nan) and not bool(result.valid)
    np.testing.assert_allclose(np.asarray(world.pose), before, atol=1e-6)


def test_column_in_the_way_is_a_collision_on_the_c_backend():
    arena = ArenaConfig(kind="room")
    world = _c_world(arena=arena, columns=np.array([[0.45, 0.0]]))
    assert bool(world.execute(jnp.asarray(tripod_params())).collided)
    world = _c_world(arena=arena, columns=np.array([[-1.0, 1.0]]))
    result = world.execute(jnp.asarray(tripod_params()))
    assert not bool(result.collided) and bool(result.valid)


@pytest.mark.slow
def test_mjx_batch_matches_c_and_flags_nan_and_collisions():
    """One MJX compile covers: backend agreement, NaN rollback, and real obstacle contacts."""
    arena = ArenaConfig(kind="room")
    columns = np.array([[0.45, 0.0]])
    world_cfg = WorldConfig()
    scene = build_scene(world_cfg, arena, columns)
    batch = MjxBatchWorld(scene, world_cfg, ControllerConfig())
    params = _random_params(8)
    params[1] = still_params()
    params[2, 7] = np.nan
    data, result = batch.execute_batch(batch.reset_batch(8), jnp.asarray(params))
    jax.block_until_ready(result)
    assert bool(result.collided[0]) and not bool(result.collided[1])  # tripod walks into the column
    assert bool(result.nan[2]) and not bool(result.valid[2])
    np.testing.assert_allclose(np.asarray(data.qpos[2]), np.asarray(batch.reset_batch(1).qpos[0]), atol=1e-6)
    c_world = MujocoWorld(scene, world_cfg, ControllerConfig())
    for i in range(8):
        if i == 2:
            continue
        c_world.reset()
        c = c_world.execute(jnp.asarray(params[i]))
        assert bool(c.collided) == bool(result.collided[i])
        np.testing.assert_allclose(np.asarray(c.descriptor), np.asarray(result.descriptor[i]), atol=BACKEND_TOLERANCE_M)
        np.testing.assert_allclose(np.asarray(c.path), np.asarray(result.path[i]), atol=BACKEND_TOLERANCE_M)
        np.testing.assert_array_equal(np.asarray(result.path[i, 0]), np.asarray(result.start_pose[i, :2]))
        np.testing.assert_array_equal(np.asarray(result.path[i, -1]), np.asarray(result.end_pose[i, :2]))
    committed = jax.device_put(jnp.asarray(params), jax.devices()[0])  # as a jitted selection's output is
    before = compile_count()
    jax.block_until_ready(batch.execute_batch(data, committed))  # its own output data and committed genotypes
    assert compile_count() == before, "the behaviour compiled again for committed arguments"


def test_room_walls_face_inwards():
    scene = build_scene(WorldConfig(), ArenaConfig(kind="room", room_size=4.0))
    m = scene.model
    for gid in scene.obstacle_geoms:
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[gid])
        z_axis = rot.reshape(3, 3)[:, 2]
        np.testing.assert_allclose(z_axis, -m.geom_pos[gid] / np.linalg.norm(m.geom_pos[gid]), atol=1e-9)


UNSTABLE = WorldConfig(sim_dt=0.1, ctrl_dt=0.1, solver_iterations=1, ls_iterations=1)
"""Physics steps so coarse that every gait diverges: the behaviours are non-finite one after another."""


def _assert_diverged_and_rolled_back(result, before: np.ndarray, after: np.ndarray) -> None:
    """A flagged, invalid behaviour whose outputs are all NaN and that left the robot where it stood."""
    assert np.all(result.nan) and not np.any(result.valid) and not np.any(result.fell)
    for value in (result.end_pose, result.local_end_pose, result.descriptor, result.trajectory.states):
        assert np.isnan(np.asarray(value)).all()
    np.testing.assert_array_equal(after, before)


@pytest.mark.parametrize("path", ["rollout", "stepped", "seed_worlds"])
def test_non_finite_behaviours_in_a_row_are_each_flagged_on_the_c_backend(path: str):
    """MuJoCo's own alarm counts survive a rollback and its rollout, and its auto-reset makes a
    diverged state finite at the origin: the flag is decided from each behaviour's states."""
    from rfqd_jax.world.seed_worlds import MujocoSeedWorlds

    scene = build_scene(UNSTABLE, ArenaConfig())
    if path == "seed_worlds":
        worlds = MujocoSeedWorlds([scene, scene], UNSTABLE, ControllerConfig())
        execute, pose = (lambda p: worlds.execute(np.stack([p, p]))), (lambda: np.asarray(worlds.poses()))
    else:
        world = MujocoWorld(scene, UNSTABLE, ControllerConfig())
        observer = (lambda m, d: None) if path == "stepped" else None
        execute, pose = (lambda p: world.execute(jnp.asarray(p), observer=observer)), (lambda: np.asarray(world.pose))
    for params in _random_params(3, seed=1)[1:]:  # two in a row
        before = pose()
        result = execute(params)
        _assert_diverged_and_rolled_back(result, before, pose())


@pytest.mark.slow
def test_non_finite_behaviours_in_a_row_are_each_flagged_on_mjx():
    """The batched seed worlds (one vmapped MJX behaviour for all seeds, that of MjxWorld too)."""
    from rfqd_jax.world.seed_worlds import MjxSeedWorlds

    scene = build_scene(UNSTABLE, ArenaConfig())
    worlds = MjxSeedWorlds([scene, scene], UNSTABLE, ControllerConfig())
    for params in _random_params(3, seed=1)[1:]:
        before = np.asarray(worlds.data.qpos)
        result = worlds.execute(jnp.asarray(np.stack([params, params])))
        for seed in range(2):
            _assert_diverged_and_rolled_back(jax.tree_util.tree_map(lambda x: x[seed], result), before[seed], np.asarray(worlds.data.qpos)[seed])
