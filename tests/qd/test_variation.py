"""Iso+LineDD: moments of the offspring distribution, clipping, and emission from an archive."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.qd import VariationParams, add, emit, grid_repertoire, iso_line_dd


def test_offspring_moments_match_the_formula() -> None:
    n, iso, line = 200_000, 0.01, 0.2
    x = np.array([0.5, 0.5, 0.5, 0.5], np.float32)
    y = np.array([0.5, 0.6, 0.3, 0.9], np.float32)
    z = np.asarray(
        iso_line_dd(jax.random.key(0), jnp.tile(x, (n, 1)), jnp.tile(y, (n, 1)), iso, line), np.float64
    )
    diff = (y - x).astype(np.float64)
    cov = iso**2 * np.eye(4) + line**2 * np.outer(diff, diff)
    # The mean's standard error is sqrt(var / n) <= 0.08 / 447 ~ 2e-4.
    np.testing.assert_allclose(z.mean(axis=0), x, atol=1e-3)
    # A sample covariance's standard error is about sqrt(cov_ii cov_jj / n); allow 5 of them.
    tolerance = 5 * np.sqrt(np.outer(np.diag(cov), np.diag(cov)) / n)
    assert np.all(np.abs(np.cov(z, rowvar=False) - cov) < tolerance)


def test_line_noise_is_one_scalar_per_offspring() -> None:
    x = jnp.full((1_000, 3), 0.5)
    y = jnp.tile(jnp.array([0.6, 0.3, 0.7]), (1_000, 1))
    z = np.asarray(iso_line_dd(jax.random.key(1), x, y, 0.0, 0.1), np.float64)
    steps = (z - 0.5) / np.array([0.1, -0.2, 0.2])
    np.testing.assert_allclose(steps, np.repeat(steps[:, :1], 3, axis=1), atol=1e-5)
    assert 0.08 < steps[:, 0].std() < 0.12


def test_offspring_are_clipped_to_the_unit_box() -> None:
    n, iso, line = 100_000, 0.05, 1.0
    x, y = jnp.full((n, 1), 0.98), jnp.zeros((n, 1))
    z = np.asarray(iso_line_dd(jax.random.key(2), x, y, iso, line))[:, 0]
    assert z.min() >= 0.0 and z.max() <= 1.0
    # Before clipping z ~ N(0.98, iso^2 + (line * 0.98)^2).
    std = math.sqrt(iso**2 + (line * 0.98) ** 2)
    phi = lambda t: 0.5 * (1 + math.erf(t / math.sqrt(2)))  # noqa: E731
    assert abs(np.mean(z == 1.0) - (1 - phi(0.02 / std))) < 0.006
    assert abs(np.mean(z == 0.0) - phi(-0.98 / std)) < 0.006


def test_emit_draws_both_parents_from_the_archive() -> None:
    rep = grid_repertoire((2, 2), 3, 0.0, 2.0)
    a, b = np.array([0.4, 0.5, 0.6], np.float32), np.array([0.5, 0.5, 0.45], np.float32)
    rep, _ = add(rep, jnp.asarray(np.stack([a, b])), jnp.array([[0.5, 0.5], [1.5, 1.5]]), jnp.zeros(2))
    copies = np.asarray(emit(jax.random.key(0), rep, 500, VariationParams(iso_sigma=0.0, line_sigma=0.0)))
    is_a, is_b = np.all(copies == a, axis=1), np.all(copies == b, axis=1)
    assert np.all(is_a | is_b) and 200 < is_a.sum() < 300
    # With line noise only, each child lies on the line through a and b (or is a copy); a step
    # far enough to be clipped would need more than 10 sigma.
    z = np.asarray(emit(jax.random.key(1), rep, 500, VariationParams(iso_sigma=0.0, line_sigma=0.3)), np.float64)
    t = (z[:, 0] - a[0]) / (b[0] - a[0])
    on_line = np.all(np.abs(a + t[:, None] * (b - a) - z) < 1e-5, axis=1)
    assert np.all(on_line | np.all(np.abs(z - a) < 1e-6, axis=1) | np.all(np.abs(z - b) < 1e-6, axis=1))
    assert np.sum(~np.all(np.abs(z - a) < 1e-6, axis=1) & ~np.all(np.abs(z - b) < 1e-6, axis=1)) > 100


def test_emit_is_reproducible_and_empty_archive_gives_nan() -> None:
    rep = grid_repertoire((2, 2), 3, 0.0, 2.0)
    assert bool(jnp.all(jnp.isnan(emit(jax.random.key(0), rep, 4, VariationParams()))))
    rep, _ = add(rep, jnp.full((1, 3), 0.5), jnp.ones((1, 2)), jnp.zeros(1))
    first = emit(jax.random.key(5), rep, 8, VariationParams())
    np.testing.assert_array_equal(np.asarray(first), np.asarray(emit(jax.random.key(5), rep, 8, VariationParams())))
    assert first.shape == (8, 3)
