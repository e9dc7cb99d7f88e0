"""Normaliser: masked fit, std floor, round trip."""

import jax.numpy as jnp
import numpy as np

from rfqd_jax.model.normalizer import fit_normalizer, identity_normalizer


def test_fit_uses_only_masked_rows_and_round_trips():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(50, 4)).astype(np.float32)
    mask = np.arange(50) % 3 != 0
    data[~mask] = np.nan  # rows outside the mask must not matter, even non-finite
    norm = fit_normalizer(jnp.asarray(data), jnp.asarray(mask))
    np.testing.assert_allclose(norm.mean, data[mask].mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.std, data[mask].std(0), rtol=1e-5)
    x = jnp.asarray(data[mask])
    z = norm.normalize(x)
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(0), 1.0, rtol=1e-5)
    np.testing.assert_allclose(norm.denormalize(z), x, rtol=1e-5, atol=1e-5)


def test_std_floor_and_empty_mask():
    data = jnp.stack([jnp.full((10,), 7.0), jnp.arange(10.0)], axis=1)
    norm = fit_normalizer(data, jnp.ones((10,), bool), std_floor=1e-3)
    np.testing.assert_allclose(norm.std, [1e-3, np.std(np.arange(10.0))], rtol=1e-6)
    np.testing.assert_allclose(norm.mean, [7.0, 4.5], rtol=1e-6)
    empty = fit_normalizer(data, jnp.zeros((10,), bool))
    ident = identity_normalizer(2)
    np.testing.assert_array_equal(empty.mean, ident.mean)
    np.testing.assert_array_equal(empty.std, ident.std)
