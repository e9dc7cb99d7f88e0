"""Archive statistics against hand computations."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from rfqd_jax.qd import add, archive_stats, grid_repertoire


def test_stats_of_a_partly_filled_archive() -> None:
    rep = grid_repertoire((2, 5), 1, 0.0, 1.0)
    rep, _ = add(rep, jnp.zeros((3, 1)), rep.centroids[jnp.array([0, 4, 7])], jnp.array([-1.0, -math.pi, 0.0]))
    stats = archive_stats(rep)
    np.testing.assert_allclose(float(stats.qd_score), (math.pi - 1.0) + 0.0 + math.pi, rtol=1e-6)
    np.testing.assert_allclose(float(stats.coverage), 0.3, rtol=1e-6)
    assert float(stats.max_fitness) == 0.0 and int(stats.num_filled) == 3
    np.testing.assert_allclose(float(archive_stats(rep, 0.0).qd_score), -1.0 - math.pi, rtol=1e-6)


def test_stats_of_an_empty_archive() -> None:
    stats = archive_stats(grid_repertoire((4, 4), 2, -1.0, 1.0))
    assert float(stats.qd_score) == 0.0 and float(stats.coverage) == 0.0 and int(stats.num_filled) == 0
    assert float(stats.max_fitness) == -np.inf
