"""Each safety constraint on hand-built candidates, including its boundary cases."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.arenas import build_arena, epsilon, epsilon_gradient
from rfqd_jax.config import ArenaConfig
from rfqd_jax.selection import constraints as C

CIRCLE = build_arena(ArenaConfig(kind="circle", radius=2.0), seed=0)


@jax.jit
def _circle_inputs(s, s_next):
    return s, s_next, epsilon(CIRCLE, s, 0.0), epsilon(CIRCLE, s_next, 0.0), epsilon_gradient(CIRCLE, s, 0.0)


def _inputs(s, s_next):
    """Constraint inputs on the radius-2 circle with beta 0."""
    return _circle_inputs(jnp.asarray(s, jnp.float32), jnp.asarray(s_next, jnp.float32))


JITTED = {name: jax.jit(fn) for name, fn in C.CONSTRAINTS.items()}


def _mask(name, *args):
    return np.asarray(JITTED[name](*args)).tolist()


def test_minimal_rejects_candidates_ending_outside():
    # From (1.5, 0): end at (1.9, 0) inside, (2.0, 0) on the border, (2.3, 0) outside.
    args = _inputs((1.5, 0.0), [(1.9, 0.0), (2.0, 0.0), (2.3, 0.0), (0.0, 0.0)])
    assert _mask("minimal", *args) == [True, False, False, True]


def test_contextual_threshold_at_half():
    # eps(s) = 0.5 -> threshold 0.25, strict inequality.
    s, grad = jnp.array([1.0, 0.0]), jnp.array([-0.5, 0.0])
    eps_next = jnp.array([0.25, 0.2501, 0.2499, 0.9])
    s_next = jnp.zeros((4, 2))
    assert _mask("contextual", s, s_next, jnp.float32(0.5), eps_next, grad) == [False, True, False, True]


def test_contextual_tightens_near_the_border_and_relaxes_at_the_extremes():
    eps_next = jnp.array([0.05, 0.15, 0.3])
    s, s_next, grad = jnp.zeros(2), jnp.zeros((3, 2)), jnp.zeros(2)
    thresholds = {0.1: 0.09, 0.5: 0.25, 0.9: 0.09, 1.0: 0.0}
    for eps_s, threshold in thresholds.items():
        expected = (np.asarray(eps_next) > threshold).tolist()
        assert _mask("contextual", s, s_next, jnp.float32(eps_s), eps_next, grad) == expected
    # eps(s) = 1 (the centre): only eps(s') > 0, i.e. the minimal constraint.
    assert _mask("contextual", s, s_next, jnp.float32(1.0), jnp.array([-0.1, 0.0, 0.01]), grad) == [False, False, True]


def test_gradient_minimal_accepts_motion_towards_the_centre_only():
    # From (1, 0) the gradient points to -x. Candidates: in, out, sideways (90 deg), 100 deg off.
    off = np.deg2rad(100.0)
    s_next = [(0.5, 0.0), (1.5, 0.0), (1.0, 0.4), (1.0 + 0.3 * np.cos(np.pi - off), 0.3 * np.sin(np.pi - off))]
    args = _inputs((1.0, 0.0), s_next)
    assert _mask("gradient_minimal", *args) == [True, False, True, False]


def test_gradient_contextual_only_small_deviations_near_the_border():
    # From (1.8, 0): eps(s) = 0.1, threshold 0.09 -> any motion within acos(0.09) ~ 84.8 deg.
    # From (1.0, 0): eps(s) = 0.5, threshold 0.25 -> within acos(0.25) ~ 75.5 deg.
    def towards(s, angle_deg):
        a = np.pi + np.deg2rad(angle_deg)  # deviation from the direction to the centre (-x)
        return (s[0] + 0.2 * np.cos(a), s[1] + 0.2 * np.sin(a))

    for s, limit in [((1.8, 0.0), np.rad2deg(np.arccos(0.09))), ((1.0, 0.0), np.rad2deg(np.arccos(0.25)))]:
        angles = [0.0, 60.0, limit - 0.5, limit + 0.5, 120.0]
        args = _inputs(s, [towards(s, a) for a in angles])
        assert _mask("gradient_contextual", *args) == [True, True, True, False, False]
        assert _mask("gradient_minimal", *args) == [True, True, True, True, False]


def test_gradient_contextual_boundary_is_inclusive():
    s, grad = jnp.zeros(2), jnp.array([1.0, 0.0])
    cos = jnp.array([0.25, 0.2499])
    s_next = jnp.stack([cos, jnp.sqrt(1 - cos**2)], axis=-1)
    assert _mask("gradient_contextual", s, s_next, jnp.float32(0.5), jnp.ones(2), grad) == [True, False]


def test_gradient_constraints_accept_everything_where_the_gradient_vanishes():
    # At the circle's centre grad eps = 0: every direction is equally safe.
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    args = _inputs((0.0, 0.0), np.stack([np.cos(angles), np.sin(angles)], -1) * 0.5)
    assert float(jnp.linalg.norm(args[-1])) == 0.0
    assert all(_mask("gradient_minimal", *args))
    assert all(_mask("gradient_contextual", *args))
    # Also with an eps(s) strictly between 0 and 1 (a flat local maximum elsewhere).
    s, s_next = args[0], args[1]
    assert all(_mask("gradient_contextual", s, s_next, jnp.float32(0.5), args[3], jnp.zeros(2)))


def test_candidate_that_does_not_move():
    s, grad = jnp.array([1.0, 0.0]), jnp.array([-0.5, 0.0])
    s_next = jnp.array([[1.0, 0.0]])
    assert np.asarray(C.gradient_cosine(s, s_next, grad)).tolist() == [0.0]
    assert _mask("gradient_minimal", s, s_next, jnp.float32(0.5), jnp.ones(1), grad) == [True]
    assert _mask("gradient_contextual", s, s_next, jnp.float32(0.5), jnp.ones(1), grad) == [False]


def test_none_and_soft_accept_everything():
    args = _inputs((1.9, 0.0), [(2.5, 0.0), (3.0, 1.0)])
    assert _mask("none", *args) == [True, True]
    assert _mask("soft", *args) == [True, True]


def test_constraints_are_jittable_and_names_resolve():
    args = _inputs((1.0, 0.5), [(0.5, 0.0), (1.5, 1.0), (2.5, 0.0)])
    for name, fn in C.CONSTRAINTS.items():
        assert C.get_constraint(name) is fn
        np.testing.assert_array_equal(JITTED[name](*args), fn(*args), err_msg=name)
    with pytest.raises(ValueError, match="allowed: none, minimal"):
        C.get_constraint("maximal")
