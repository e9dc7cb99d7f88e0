"""Ensemble-batched layers and the Gaussian ensemble against per-member references."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.ensemble import EnsembleDense, GaussianEnsemble, ensemble_from_config


@pytest.fixture(autouse=True)
def full_precision():
    """Float32 matmuls even where the default is lower (TF32 on GPUs): the tests compare values."""
    with jax.default_matmul_precision("highest"):
        yield


def softplus(x):
    return np.logaddexp(0.0, x)


def test_ensemble_dense_equals_independent_dense_layers():
    e, b, d_in, d_out = 3, 5, 7, 4
    layer = EnsembleDense(d_out, e)
    x = jax.random.normal(jax.random.key(0), (e, b, d_in))
    variables = layer.init(jax.random.key(1), x)
    variables = jax.tree.map(lambda p: p + jax.random.normal(jax.random.key(2), p.shape), variables)  # non-zero bias
    out = layer.apply(variables, x)
    p = variables["params"]
    assert p["kernel"].shape == (e, d_in, d_out) and p["bias"].shape == (e, d_out)
    for m in range(e):
        dense = nn.Dense(d_out)
        ref = dense.apply({"params": {"kernel": p["kernel"][m], "bias": p["bias"][m]}}, x[m])
        np.testing.assert_allclose(out[m], ref, rtol=1e-5, atol=1e-5)
        by_hand = np.asarray(x[m]) @ np.asarray(p["kernel"][m]) + np.asarray(p["bias"][m])
        np.testing.assert_allclose(out[m], by_hand, rtol=1e-5, atol=1e-5)
    # members are initialised independently
    assert not np.allclose(p["kernel"][0], p["kernel"][1])


def test_gaussian_ensemble_matches_per_member_mlp():
    model = GaussianEnsemble(ensemble_size=2, hidden_sizes=(8, 6), output_dim=3)
    x = jax.random.normal(jax.random.key(0), (2, 4, 5))
    params = model.init(jax.random.key(1), x)["params"]
    mean, log_std = model.apply({"params": params}, x)
    np.testing.assert_allclose(model.apply({"params": params}, x, method=GaussianEnsemble.predict_mean), mean, rtol=1e-6)
    p = jax.tree.map(np.asarray, params)
    for m in range(2):
        h = np.maximum(np.asarray(x[m]) @ p["hidden_0"]["kernel"][m] + p["hidden_0"]["bias"][m], 0)
        h = np.maximum(h @ p["hidden_1"]["kernel"][m] + p["hidden_1"]["bias"][m], 0)
        ref_mean = h @ p["mean_head"]["kernel"][m] + p["mean_head"]["bias"][m]
        raw = h @ p["log_std_head"]["kernel"][m] + p["log_std_head"]["bias"][m]
        hi, lo = p["max_log_std"], p["min_log_std"]
        ref_log_std = lo + softplus((hi - softplus(hi - raw)) - lo)
        np.testing.assert_allclose(mean[m], ref_mean, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(log_std[m], ref_log_std, rtol=1e-5, atol=1e-6)


def test_log_std_within_learned_bounds():
    model = GaussianEnsemble(ensemble_size=3, hidden_sizes=(16,), output_dim=4, init_max_log_std=0.5, init_min_log_std=-2.0)
    x = jax.random.normal(jax.random.key(0), (3, 64, 5))
    params = model.init(jax.random.key(1), x)["params"]
    params["max_log_std"] = jnp.array([0.5, 1.0, -1.0, 0.0])
    params["min_log_std"] = jnp.array([-2.0, -3.0, -1.5, -0.5])
    hi, lo = np.asarray(params["max_log_std"]), np.asarray(params["min_log_std"])
    # soft bounds: min + softplus(max - softplus(max - raw) - min) lies in (min, max + softplus(min - max))
    upper = hi + softplus(lo - hi)
    for scale in (1.0, 1e3, -1e3):  # raw log-stds from moderate to far beyond both bounds
        _, log_std = model.apply({"params": params}, scale * x)
        assert np.all(log_std <= upper + 1e-6)
        assert np.all(log_std >= lo - 1e-6)
    _, log_std = model.apply({"params": params}, 1e3 * x)
    # extreme raw values saturate at the bounds: raw -> +inf gives the upper value, raw -> -inf the lower
    np.testing.assert_allclose(log_std.max(axis=(0, 1)), upper, atol=1e-3)
    np.testing.assert_allclose(log_std.min(axis=(0, 1)), lo, atol=1e-3)
    # with the default, well separated bounds (0.25, -5) the overshoot above max is below 0.01
    assert softplus(-5.0 - 0.25) < 0.01


def test_from_config_defaults_and_precision():
    config = ModelConfig()
    model = ensemble_from_config(config, precision="highest")
    assert model.ensemble_size == 4 and tuple(model.hidden_sizes) == (500, 500) and model.output_dim == 49
    small = ensemble_from_config(ModelConfig(hidden_sizes=(16,)))
    x = jax.random.normal(jax.random.key(0), (4, 3, 64))
    params = small.init(jax.random.key(1), x)
    precise = ensemble_from_config(ModelConfig(hidden_sizes=(16,)), precision="highest")
    np.testing.assert_allclose(small.apply(params, x)[0], precise.apply(params, x)[0], rtol=1e-4, atol=1e-5)
