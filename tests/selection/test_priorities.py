"""Prioritisation: min-max rescaling over valid candidates, weights and their signs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.config import SelectionConfig
from rfqd_jax.selection.constraints import SOFT_SAFETY_WEIGHT
from rfqd_jax.selection.priorities import PriorityWeights, min_max, score

score_jit = jax.jit(score)


def _weights(safety=0.0, disagreement=0.0, novelty=0.0):
    return PriorityWeights(jnp.float32(safety), jnp.float32(disagreement), jnp.float32(novelty))


VALID = jnp.array([True, True, True, False, True])
EPS = jnp.array([0.9, 0.2, 0.5, 1.0, 0.7])
DISAGREEMENT = jnp.array([3.0, 1.0, 2.0, 0.0, 5.0])
NOVELTY = jnp.array([0.1, 0.4, 0.3, 9.0, 0.2])


def test_min_max_over_valid_entries_only():
    values = jnp.array([1.0, 3.0, 5.0, 100.0, jnp.nan])
    valid = jnp.array([True, True, True, False, False])
    np.testing.assert_allclose(min_max(values, valid), [0.0, 0.5, 1.0, 0.0, 0.0])


def test_min_max_degenerate_cases_are_zero():
    np.testing.assert_array_equal(min_max(jnp.array([2.0, 7.0]), jnp.array([True, False])), [0.0, 0.0])
    np.testing.assert_array_equal(min_max(jnp.array([2.0, 2.0]), jnp.array([True, True])), [0.0, 0.0])
    np.testing.assert_array_equal(min_max(jnp.array([2.0, 3.0]), jnp.array([False, False])), [0.0, 0.0])


def test_novelty_only_picks_the_most_novel_valid_candidate():
    s = score_jit(VALID, EPS, DISAGREEMENT, NOVELTY, _weights(novelty=1.0))
    assert int(jnp.argmax(s)) == 1  # slot 3 is more novel but not valid
    np.testing.assert_allclose(s, [0.0, 1.0, 2 / 3, -np.inf, 1 / 3], rtol=1e-6)


def test_disagreement_sign_picks_high_or_low():
    high = score_jit(VALID, EPS, DISAGREEMENT, NOVELTY, _weights(disagreement=1.0))
    low = score_jit(VALID, EPS, DISAGREEMENT, NOVELTY, _weights(disagreement=-1.0))
    assert int(jnp.argmax(high)) == 4
    assert int(jnp.argmax(low)) == 1  # slot 3 has the lowest disagreement but is masked out
    np.testing.assert_allclose(low, [-0.5, 0.0, -0.25, -np.inf, -1.0], rtol=1e-6)


def test_safety_term_is_rescaled_too():
    # Valid epsilons 0.9, 0.2, 0.5, 0.7 -> (eps - 0.2) / 0.7.
    s = score_jit(VALID, EPS, DISAGREEMENT, NOVELTY, _weights(safety=2.0))
    np.testing.assert_allclose(s, [2.0, 0.0, 0.6 / 0.7, -np.inf, 1.0 / 0.7], rtol=1e-6)


def test_equally_weighted_safety_and_low_disagreement():
    # The paper's room configuration: safety + low disagreement, equal weights.
    s = score_jit(VALID, EPS, DISAGREEMENT, NOVELTY, _weights(safety=1.0, disagreement=-1.0))
    np.testing.assert_allclose(s, [0.5, -0.0, 0.3 / 0.7 - 0.25, -np.inf, 0.5 / 0.7 - 1.0], rtol=1e-6, atol=1e-6)
    assert int(jnp.argmax(s)) == 0


def test_nothing_valid_scores_minus_infinity():
    s = score_jit(jnp.zeros(5, bool), EPS, DISAGREEMENT, NOVELTY, _weights(1.0, 1.0, 1.0))
    assert bool(jnp.all(s == -jnp.inf))


@pytest.mark.parametrize(
    "constraint, safety_weight, expected",
    [("soft", 0.0, SOFT_SAFETY_WEIGHT), ("soft", 2.5, 2.5), ("minimal", 0.0, 0.0), ("none", -1.0, -1.0)],
)
def test_weights_from_config(constraint, safety_weight, expected):
    config = SelectionConfig(constraint=constraint, safety_weight=safety_weight, disagreement_weight=-1.0)
    w = PriorityWeights.from_config(config)
    assert float(w.safety) == expected
    assert float(w.disagreement) == -1.0 and float(w.novelty) == config.novelty_weight
