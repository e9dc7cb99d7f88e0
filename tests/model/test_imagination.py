"""Imagination: integration of known increments, disagreement (eq. 1), a hand-rolled rollout, validity."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax import task
from rfqd_jax.config import ControllerConfig, ModelConfig
from rfqd_jax.controller import target_trajectory
from rfqd_jax.model.imagination import imagine, mean_pose, pairwise_disagreement
from rfqd_jax.model.normalizer import Normalizer
from rfqd_jax.model.model_state import init_model_state
from tests.helpers import compilations


@pytest.fixture(autouse=True)
def full_precision():
    """Float32 matmuls even where the default is lower (TF32 on GPUs): the tests compare values."""
    with jax.default_matmul_precision("highest"):
        yield


CTRL = ControllerConfig()
DT = 0.01


def np_compose(pose, inc):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    yaw = (pose[2] + inc[2] + np.pi) % (2 * np.pi) - np.pi
    return np.array([pose[0] + c * inc[0] - s * inc[1], pose[1] + s * inc[0] + c * inc[1], yaw])


def constant_model(config: ModelConfig, normalised_outputs: np.ndarray, target_mean: np.ndarray, target_std: np.ndarray):
    """Model state whose member e outputs ``normalised_outputs[e]`` (49,) whatever its input."""
    state = init_model_state(jax.random.key(0), config)
    params = jax.tree.map(jnp.zeros_like, state.params)
    params["mean_head"]["bias"] = jnp.asarray(normalised_outputs, jnp.float32)
    return state.replace(
        params=params,
        target_normalizer=Normalizer(mean=jnp.asarray(target_mean, jnp.float32), std=jnp.asarray(target_std, jnp.float32)),
    )


def random_params(num: int, seed: int = 0):
    return jax.random.uniform(jax.random.key(seed), (num, 36))


def test_constant_increments_integrate_like_compose_pose():
    config = ModelConfig(ensemble_size=2, hidden_sizes=(8,), model_step=2)
    rng = np.random.default_rng(0)
    target_std = rng.uniform(0.5, 2.0, 49)
    target_mean = rng.normal(size=49)
    raw = np.zeros((2, 49))
    raw[0, :3] = [0.10, 0.02, 0.30]
    raw[1, :3] = [0.05, -0.01, -0.20]
    raw[:, 3:] = rng.normal(size=(2, 46))
    z = (raw - target_mean) / target_std
    state = constant_model(config, z, target_mean, target_std)
    pred = imagine(state, random_params(3), jnp.zeros(46), config, CTRL, DT, 7)  # 7 // 2 = 3 model steps
    expected = []
    for member in range(2):
        pose = np.zeros(3)
        for _ in range(3):
            pose = np_compose(pose, raw[member, :3])
        expected.append(pose)
    expected = np.array(expected)
    assert pred.member_final_pose.shape == (3, 2, 3) and pred.member_final_pose.dtype == jnp.float32
    for b in range(3):
        np.testing.assert_allclose(pred.member_final_pose[b], expected, atol=1e-5)
    yaw = np.arctan2(np.sin(expected[:, 2]).mean(), np.cos(expected[:, 2]).mean())
    mean = np.array([expected[0, 0] + expected[1, 0], expected[0, 1] + expected[1, 1], 2 * yaw]) / 2
    np.testing.assert_allclose(pred.final_pose, np.tile(mean, (3, 1)), atol=1e-5)
    np.testing.assert_allclose(pred.descriptor, pred.final_pose[:, :2])
    np.testing.assert_allclose(pred.fitness, task.fitness(jnp.asarray(mean, jnp.float32)) * np.ones(3), atol=1e-5)
    # eq. 1 in normalised target space: the distance of the two z-vectors at every step
    np.testing.assert_allclose(pred.disagreement, np.full(3, np.linalg.norm(z[0] - z[1])), rtol=1e-5)
    assert bool(pred.valid.all())


def test_with_variance_sums_each_members_predicted_planar_variance():
    # constant heads: member e predicts log-std raw[e] before the learned bounds, whatever its input
    config = ModelConfig(ensemble_size=2, hidden_sizes=(8,), model_step=2)
    rng = np.random.default_rng(4)
    target_std = rng.uniform(0.05, 0.2, 49)
    z = rng.normal(size=(2, 49))
    state = constant_model(config, z, np.zeros(49), target_std)
    raw = rng.uniform(-3.0, 0.0, size=(2, 49))
    params = dict(state.params)
    params["log_std_head"] = {**params["log_std_head"], "bias": jnp.asarray(raw, jnp.float32)}
    state = state.replace(params=params)
    plain = imagine(state, random_params(3), jnp.zeros(46), config, CTRL, DT, 7)
    pred = imagine(state, random_params(3), jnp.zeros(46), config, CTRL, DT, 7, with_variance=True)

    def softplus(x):
        return np.log1p(np.exp(x))

    high, low = np.asarray(params["max_log_std"]), np.asarray(params["min_log_std"])
    log_std = high - softplus(high - raw)
    log_std = low + softplus(log_std - low)
    std_xy = np.exp(log_std[:, :2]) * target_std[:2]
    per_step = 0.5 * np.sum(std_xy**2, axis=-1)  # (2,): the mean of the two axes' variances
    assert plain.member_position_var is None
    np.testing.assert_allclose(pred.member_position_var, np.tile(3 * per_step, (3, 1)), rtol=1e-5)
    for field in ("final_pose", "member_final_pose", "disagreement"):  # the means are untouched
        np.testing.assert_array_equal(getattr(pred, field), getattr(plain, field))


def test_disagreement_zero_for_identical_members_and_pair_mean_for_three():
    config = ModelConfig(ensemble_size=3, hidden_sizes=(8,), model_step=5)
    z = np.random.default_rng(1).normal(size=(3, 49))
    identical = constant_model(config, np.tile(z[:1], (3, 1)), np.zeros(49), np.ones(49))
    pred = imagine(identical, random_params(2), jnp.zeros(46), config, CTRL, DT, 20)
    np.testing.assert_array_equal(pred.disagreement, np.zeros(2))
    np.testing.assert_array_equal(pred.member_final_pose[:, 0], pred.member_final_pose[:, 2])
    distinct = constant_model(config, z, np.zeros(49), np.ones(49))
    pred = imagine(distinct, random_params(2), jnp.zeros(46), config, CTRL, DT, 20)
    pairs = [np.linalg.norm(z[i] - z[j]) for i, j in itertools.combinations(range(3), 2)]
    np.testing.assert_allclose(pred.disagreement, np.full(2, np.mean(pairs)), rtol=1e-5)
    ordered = [np.linalg.norm(z[i] - z[j]) for i in range(3) for j in range(3) if i != j]
    np.testing.assert_allclose(pairwise_disagreement(jnp.asarray(z)[:, None, :]), [np.mean(ordered)], rtol=1e-5)


def test_circular_mean_of_yaw():
    poses = jnp.array([[[1.0, 2.0, 3.0], [3.0, 0.0, -3.0]]])
    np.testing.assert_allclose(mean_pose(poses)[0, :2], [2.0, 1.0])
    assert abs(abs(float(mean_pose(poses)[0, 2])) - np.pi) < 1e-5  # not the arithmetic mean 0


def np_member_mean(p, member, x):
    h = np.maximum(x @ p["hidden_0"]["kernel"][member] + p["hidden_0"]["bias"][member], 0)
    h = np.maximum(h @ p["hidden_1"]["kernel"][member] + p["hidden_1"]["bias"][member], 0)
    return h @ p["mean_head"]["kernel"][member] + p["mean_head"]["bias"][member]


def test_matches_hand_rolled_per_member_rollout():
    config = ModelConfig(ensemble_size=3, hidden_sizes=(16, 16), model_step=2)
    rng = np.random.default_rng(2)
    state = init_model_state(jax.random.key(3), config)
    state = state.replace(
        params=jax.tree.map(lambda a: a + 0.05 * jax.random.normal(jax.random.key(4), a.shape), state.params),
        input_normalizer=Normalizer(
            mean=jnp.asarray(rng.normal(size=82), jnp.float32), std=jnp.asarray(rng.uniform(0.5, 2, 82), jnp.float32)
        ),
        target_normalizer=Normalizer(
            mean=jnp.asarray(0.05 * rng.normal(size=49), jnp.float32),
            std=jnp.asarray(rng.uniform(0.05, 0.2, 49), jnp.float32),
        ),
    )
    params = random_params(2, seed=5)
    start = rng.normal(size=46).astype(np.float32)
    pred = imagine(state, params, jnp.asarray(start), config, CTRL, DT, 6)
    p = jax.tree.map(lambda a: np.asarray(a, np.float64), state.params)
    in_mean, in_std = np.asarray(state.input_normalizer.mean), np.asarray(state.input_normalizer.std)
    out_mean, out_std = np.asarray(state.target_normalizer.mean), np.asarray(state.target_normalizer.std)
    actions = np.asarray(target_trajectory(params, 6, DT, CTRL))  # (2, 6, 18)
    for b in range(2):
        states, poses = [start.astype(np.float64)] * 3, [np.zeros(3)] * 3
        disagreement = 0.0
        for k in range(3):
            window = actions[b, 2 * k : 2 * k + 2].reshape(-1)  # actions[t0], actions[t0 + 1]
            outs = [np_member_mean(p, m, (np.concatenate([states[m], window]) - in_mean) / in_std) for m in range(3)]
            disagreement += np.mean([np.linalg.norm(outs[i] - outs[j]) for i, j in itertools.combinations(range(3), 2)])
            for m in range(3):
                delta = outs[m] * out_std + out_mean
                poses[m] = np_compose(poses[m], delta[:3])
                states[m] = states[m] + delta[3:]
        np.testing.assert_allclose(pred.member_final_pose[b], np.array(poses), rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(pred.disagreement[b], disagreement / 3, rtol=1e-4)


def test_non_finite_prediction_is_invalid_and_precision_argument():
    config = ModelConfig(ensemble_size=2, hidden_sizes=(8,), model_step=10)
    z = np.zeros((2, 49))
    z[1, 7] = np.nan
    broken = constant_model(config, z, np.zeros(49), np.ones(49))
    pred = imagine(broken, random_params(4), jnp.zeros(46), config, CTRL, DT, 30)
    assert not bool(pred.valid.any())
    state = init_model_state(jax.random.key(1), config)
    default = imagine(state, random_params(4), jnp.zeros(46), config, CTRL, DT, 30)
    highest = imagine(state, random_params(4), jnp.zeros(46), config, CTRL, DT, 30, precision="highest")
    assert bool(default.valid.all())
    np.testing.assert_allclose(default.final_pose, highest.final_pose, rtol=1e-3, atol=1e-4)


def test_no_recompilation_with_new_inputs():
    config = ModelConfig(ensemble_size=2, hidden_sizes=(8,), model_step=3)
    first = init_model_state(jax.random.key(0), config)
    out = imagine(first, random_params(5, 0), jnp.zeros(46), config, CTRL, DT, 30)
    size = compilations(imagine)
    second = init_model_state(jax.random.key(1), config)
    second = second.replace(input_normalizer=second.input_normalizer.replace(std=second.input_normalizer.std * 2))
    again = imagine(second, random_params(5, 1), jnp.ones(46), config, CTRL, DT, 30)
    assert compilations(imagine) == size
    assert again.fitness.shape == (5,) and again.fitness.dtype == jnp.float32
    assert not np.allclose(out.final_pose, again.final_pose)
