"""Physical checks of assets/hexapod.xml on the MuJoCo C backend (fast, same XML as MJX)."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from rfqd_jax.config import ArenaConfig, ControllerConfig, WorldConfig
from rfqd_jax.controller import target_trajectory
from rfqd_jax.state import pose_from_qpos
from rfqd_jax.world.mujoco_world import MujocoWorld
from rfqd_jax.world.scene import build_scene
from tests.helpers import tripod_params


@pytest.fixture(scope="module")
def world() -> MujocoWorld:
    cfg = WorldConfig()
    return MujocoWorld(build_scene(cfg, ArenaConfig()), cfg, ControllerConfig())


def test_model_matches_the_pexod_urdf():
    scene = build_scene(WorldConfig(), ArenaConfig())
    m = scene.model
    assert (m.nq, m.nv, m.nu) == (25, 24, 18)
    assert sum(m.body_mass) == pytest.approx(2.4683, abs=1e-3)
    np.testing.assert_allclose(m.jnt_range[1:], np.tile([-1.5708, 1.5708], (18, 1)), atol=1e-6)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "torso")
    np.testing.assert_allclose(m.geom_size[torso], [0.114, 0.0905, 0.021], atol=1e-6)
    coxa0 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "coxa_0")
    np.testing.assert_allclose(m.body_pos[coxa0][:2], [0.093, -0.053], atol=1e-6)
    assert m.npair == 7  # six feet and the torso against the floor, nothing else
    assert m.opt.timestep == pytest.approx(0.005)


def _step(m: mujoco.MjModel, d: mujoco.MjData, ctrl: np.ndarray) -> None:
    """One control step (two physics steps of 0.005 s) holding the targets ``ctrl`` (18,)."""
    d.ctrl[:] = ctrl
    for _ in range(2):
        mujoco.mj_step(m, d)


@pytest.fixture()
def stepped() -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The circle scene's model and a fresh data at the initial pose, stepped here from Python."""
    m = build_scene(WorldConfig(), ArenaConfig()).model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def test_stands_still_for_five_seconds(stepped):
    m, d = stepped
    heights, xy = [], []
    for _ in range(500):
        _step(m, d, np.zeros(18))
        heights.append(d.qpos[2])
        xy.append(d.qpos[:2].copy())
    assert 0.12 < heights[-1] < 0.145  # the URDF's standing height is ~0.136 m
    assert abs(heights[-1] - heights[100]) < 1e-3  # settled after 1 s, no sinking
    assert np.linalg.norm(xy[-1]) < 5e-3 and np.linalg.norm(xy[-1] - xy[100]) < 1e-3
    assert abs(float(pose_from_qpos(jnp.asarray(d.qpos, jnp.float32))[2])) < 1e-2


def test_joints_track_their_targets(stepped):
    m, d = stepped
    hold = np.tile([0.3, 0.4, -0.4], 6)
    for _ in range(50):
        _step(m, d, hold)
    assert np.abs(d.qpos[7:] - hold).max() < 0.03  # static error of the position servo
    actions = np.asarray(target_trajectory(jnp.asarray(tripod_params()), 300, 0.01))
    errors = []
    for ctrl in actions:
        _step(m, d, ctrl)
        errors.append(np.abs(d.qpos[7:] - ctrl).mean())
    assert np.mean(errors) < 0.1  # dynamic tracking error of the gait, rad


def test_tripod_walks_forward_and_backward(world):
    world.reset()
    fwd = world.execute(jnp.asarray(tripod_params(0.25)))
    world.reset()
    bwd = world.execute(jnp.asarray(tripod_params(0.75)))
    assert float(fwd.descriptor[0]) > 0.3 and float(bwd.descriptor[0]) < -0.3
    assert bool(fwd.valid) and bool(bwd.valid)


@pytest.mark.slow
def test_a_thousand_random_controllers_stay_physical(world):
    rng = np.random.default_rng(0)
    min_height, nans, spread = np.inf, 0, []
    world.reset()
    for params in rng.uniform(size=(1000, 36)).astype(np.float32):
        result = world.execute(jnp.asarray(params))
        nans += int(result.nan)
        min_height = min(min_height, float(np.min(result.trajectory.states[:, 0])))
        spread.append(np.linalg.norm(np.asarray(result.descriptor)))
        if np.linalg.norm(np.asarray(world.pose[:2])) > 5.0:
            world.reset()
    assert nans == 0
    assert min_height > 0.021  # torso half-height: the box never sinks through the floor
    assert np.percentile(spread, 90) > 0.1  # random gaits do move the robot
