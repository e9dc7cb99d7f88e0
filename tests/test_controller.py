import math

import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.config import ControllerConfig
from rfqd_jax.controller import joint_targets, signals, target_trajectory


def _params(hip=(1.0, 0.0, 0.5), pitch=(1.0, 0.0, 0.5)) -> jnp.ndarray:
    return jnp.asarray(np.tile(np.array(hip + pitch, np.float32), 6))


def _centre_weight(sigma: float = 10 / 3, half: int = 10) -> float:
    return 1.0 / sum(math.exp(-0.5 * (d / sigma) ** 2) for d in range(-half, half + 1))


def test_square_wave_plateaus_and_edge_values():
    sig = np.asarray(signals(_params()))[0]
    assert sig.shape == (100,)
    np.testing.assert_allclose(sig[10:40], 1.0, atol=1e-6)  # far from both edges: the full amplitude
    np.testing.assert_allclose(sig[60:90], -1.0, atol=1e-6)
    # at the falling edge (sample 50) ten +1 taps meet eleven -1 taps: value = -centre weight
    np.testing.assert_allclose(sig[50], -_centre_weight(), atol=1e-6)
    # the rising edge wraps around the period (circular kernel): sample 0 = +centre weight
    np.testing.assert_allclose(sig[0], _centre_weight(), atol=1e-6)


def test_phase_rotates_left_and_amplitude_scales():
    base = np.asarray(signals(_params()))[0]
    shifted = np.asarray(signals(_params(hip=(0.5, 0.25, 0.5))))[0]
    np.testing.assert_allclose(shifted, 0.5 * np.roll(base, -25), atol=1e-6)


@pytest.mark.parametrize("duty,value", [(0.0, -1.0), (1.0, 1.0)])
def test_duty_extremes_are_constant(duty, value):
    sig = np.asarray(signals(_params(hip=(1.0, 0.3, duty))))[0]
    np.testing.assert_allclose(sig, value, atol=1e-6)


def test_joint_targets_signs_and_scales():
    params = _params(hip=(1.0, 0.0, 1.0), pitch=(1.0, 0.0, 0.0))  # hip signal +1, pitch signal -1
    targets = np.asarray(joint_targets(params, 0.37))
    assert targets.shape == (18,)
    np.testing.assert_allclose(targets[0::3], -math.pi / 8, atol=1e-6)
    np.testing.assert_allclose(targets[1::3], -math.pi / 4, atol=1e-6)
    np.testing.assert_allclose(targets[2::3], -math.pi / 4, atol=1e-6)


def test_trajectory_samples_at_100_hz_with_a_one_second_period():
    params = jnp.asarray(np.random.default_rng(0).uniform(size=36), jnp.float32)
    traj = np.asarray(target_trajectory(params, 300, 0.01))
    assert traj.shape == (300, 18)
    np.testing.assert_allclose(traj[:100], traj[100:200], atol=1e-6)
    np.testing.assert_allclose(traj[37], np.asarray(joint_targets(params, 0.37)), atol=1e-6)
    sig = np.asarray(signals(params))
    np.testing.assert_allclose(traj[37, 3], -math.pi / 8 * sig[2, 37], atol=1e-6)  # leg 1 hip


def test_batched_params():
    params = jnp.asarray(np.random.default_rng(1).uniform(size=(4, 36)), jnp.float32)
    batched = np.asarray(target_trajectory(params, 50, 0.01))
    single = np.stack([np.asarray(target_trajectory(p, 50, 0.01)) for p in params])
    np.testing.assert_allclose(batched, single, atol=1e-6)


def test_custom_resolution():
    cfg = ControllerConfig(samples_per_period=20, kernel_half_width=0)
    sig = np.asarray(signals(_params(hip=(1.0, 0.0, 0.25)), cfg))[0]
    np.testing.assert_allclose(sig, [1.0] * 5 + [-1.0] * 15, atol=1e-6)


def test_non_finite_parameters_give_nan_targets_for_that_leg_only():
    params = np.asarray(_params()).copy()
    params[4] = np.nan  # leg 0, pitch phase
    targets = np.asarray(target_trajectory(jnp.asarray(params), 10, 0.01))
    assert np.isnan(targets[:, 1:3]).all() and np.isfinite(targets[:, 0]).all()
    assert np.isfinite(targets[:, 3:]).all()
