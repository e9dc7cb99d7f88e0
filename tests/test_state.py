import jax.numpy as jnp
import mujoco
import numpy as np

from rfqd_jax import state
from rfqd_jax.world.scene import hexapod_xml_path


def test_compose_and_relative_are_inverse():
    rng = np.random.default_rng(0)
    ref = jnp.asarray(rng.uniform(-2, 2, size=(50, 3)))
    inc = jnp.asarray(rng.uniform(-1, 1, size=(50, 3)))
    np.testing.assert_allclose(np.asarray(state.relative_pose(ref, state.compose_pose(ref, inc))), np.asarray(inc), atol=1e-5)


def test_compose_pose_known_value():
    out = state.compose_pose(jnp.asarray([1.0, 2.0, np.pi / 2]), jnp.asarray([0.5, 0.0, 0.1]))
    np.testing.assert_allclose(np.asarray(out), [1.0, 2.5, np.pi / 2 + 0.1], atol=1e-6)


def test_model_state_matches_mujoco_frames():
    model = mujoco.MjModel.from_xml_path(hexapod_xml_path())
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    quat = rng.normal(size=4)
    data.qpos[3:7] = quat / np.linalg.norm(quat)
    data.qpos[7:] = rng.uniform(-1, 1, 18)
    data.qvel[:] = rng.normal(size=24)
    mujoco.mj_forward(model, data)
    s = np.asarray(state.model_state(jnp.asarray(data.qpos), jnp.asarray(data.qvel)))
    assert s.shape == (state.STATE_DIM,)
    rot = data.xmat[1].reshape(3, 3)  # torso body -> world
    np.testing.assert_allclose(s[state.UP], rot.T @ np.array([0, 0, 1.0]), atol=1e-5)
    np.testing.assert_allclose(s[state.LIN_VEL], rot.T @ data.qvel[0:3], atol=1e-5)
    np.testing.assert_allclose(s[state.ANG_VEL], data.qvel[3:6], atol=1e-6)
    np.testing.assert_allclose(s[state.JOINT_POS], data.qpos[7:], atol=1e-6)
    yaw = np.arctan2(rot[1, 0], rot[0, 0])
    np.testing.assert_allclose(float(state.quat_to_yaw(jnp.asarray(data.qpos[3:7]))), yaw, atol=1e-5)
