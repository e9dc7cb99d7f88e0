"""Risk measures at the border: the members' worst and a lower confidence bound, for every constraint.

The arena is the radius-2 circle with beta 0, where ``eps(x) = (2 - |x|) / 2`` and
``|grad eps| = 0.5`` away from the centre, so every bound below is checked against numbers
worked out by hand.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.arenas import build_arena, epsilon
from rfqd_jax.config import ArenaConfig, SelectionConfig
from rfqd_jax.selection.constraints import CONSTRAINTS
from rfqd_jax.selection.policy import SelectionParams, select
from rfqd_jax.selection.risk import LCB, RISKS, WORST_MEMBER, RiskParams, judged
from tests.helpers import compilations
from tests.selection.test_policy import _view

CIRCLE = build_arena(ArenaConfig(kind="circle", radius=2.0), seed=0)
FACING_OUT = jnp.array([1.5, 0.0, 0.0])  # eps 0.25; a local +x move walks towards the border


def _params(constraint: str, risk: str, kappa: float = 1.0, **weights) -> SelectionParams:
    return SelectionParams.from_config(SelectionConfig(constraint=constraint, risk=risk, kappa=kappa, **weights), 0.0)


def _members(*per_candidate):
    """(C, E, 3) local end poses from per-candidate lists of (x, y) moves (yaw 0)."""
    return np.array([[(x, y, 0.0) for x, y in moves] for moves in per_candidate], np.float32)


def _mean(members):
    return members.mean(axis=1)


def test_worst_member_rejects_a_mean_inside_with_a_member_on_the_border():
    # candidate 0: members end at x = 1.6 and 2.0 (the border), mean 1.8 inside;
    # candidate 1: members end at 1.0 and 1.2, all inside
    members = _members([(0.1, 0.0), (0.5, 0.0)], [(-0.5, 0.0), (-0.3, 0.0)])
    view = _view(_mean(members), novelty=[1.0, 0.0], members=members)
    mean = select(FACING_OUT, view, CIRCLE, _params("minimal", "mean"))
    worst = select(FACING_OUT, view, CIRCLE, _params("minimal", WORST_MEMBER))
    assert (int(mean.index), int(mean.num_safe)) == (0, 2)
    assert (int(worst.index), int(worst.num_safe)) == (1, 1)
    assert float(worst.end_epsilon) == pytest.approx((2.0 - 1.2) / 2.0, abs=1e-6)  # its worst member's


def test_lcb_of_epsilon_is_the_members_mean_minus_kappa_spreads():
    # members end at 1.6 and 1.8: eps 0.2 and 0.1; each predicts a position variance of 0.04 m^2,
    # which |grad eps|^2 = 0.25 turns into 0.01; the spread over members adds 0.0025
    members = _members([(0.1, 0.0), (0.3, 0.0)])
    xy = jnp.asarray(members[..., :2]) + FACING_OUT[:2]
    var = jnp.full((1, 2), 0.04)
    bound = np.sqrt(0.0025 + 0.01)
    for kappa in (0.0, 1.0, 2.0):
        got = judged(lambda p: epsilon(CIRCLE, p, 0.0), xy, var, RiskParams(LCB, jnp.float32(kappa)))
        assert float(got[0]) == pytest.approx(0.15 - kappa * bound, abs=1e-6)
    view = _view(_mean(members), members=members, member_var=var)
    assert int(select(FACING_OUT, view, CIRCLE, _params("minimal", LCB, kappa=1.0)).num_safe) == 1  # 0.038 > 0
    assert int(select(FACING_OUT, view, CIRCLE, _params("minimal", LCB, kappa=2.0)).num_safe) == 0  # -0.074


def test_contextual_under_each_risk_at_its_threshold():
    # From (1, 0): eps 0.5, threshold 0.25. Members end with eps 0.30 and 0.24: the mean (0.27) passes,
    # the worst member fails, and the lcb passes only for a small kappa.
    robot = jnp.array([1.0, 0.0, 0.0])
    members = _members([(0.4, 0.0), (0.52, 0.0)])
    view = _view(_mean(members), members=members)
    # the members' margins are 0.05 and -0.01: mean 0.02, standard deviation 0.03
    for risk, kappa, expected in [("mean", 1.0, 1), (WORST_MEMBER, 1.0, 0), (LCB, 0.5, 1), (LCB, 1.0, 0)]:
        got = int(select(robot, view, CIRCLE, _params("contextual", risk, kappa=kappa)).num_safe)
        assert got == expected, (risk, kappa)


@pytest.mark.parametrize("constraint", ["gradient_minimal", "gradient_contextual"])
def test_gradient_constraints_judge_every_members_direction(constraint):
    # From (1.5, 0) the gradient points to -x. Member 0 walks to the centre; member 1 at 100 degrees
    # from it (outwards): the mean direction is within 50 degrees of the gradient.
    off = np.deg2rad(100.0)
    members = _members([(-0.3, 0.0), (0.3 * np.cos(np.pi - off), -0.3 * np.sin(np.pi - off))])
    robot = jnp.array([1.5, 0.0, np.pi])  # facing the centre: local -x is world +x
    members = members * np.array([-1.0, -1.0, 1.0], np.float32)  # local moves of a robot facing -x
    view = _view(_mean(members), members=members)
    assert int(select(robot, view, CIRCLE, _params(constraint, "mean")).num_safe) == 1
    assert int(select(robot, view, CIRCLE, _params(constraint, WORST_MEMBER)).num_safe) == 0
    assert int(select(robot, view, CIRCLE, _params(constraint, LCB, kappa=3.0)).num_safe) == 0


@pytest.mark.parametrize("risk", RISKS)
@pytest.mark.parametrize("constraint", ["gradient_minimal", "gradient_contextual"])
def test_at_the_centre_every_direction_passes_under_every_risk(constraint, risk):
    members = _members([(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0)], [(0.5, 0.5), (-0.5, -0.5), (0.0, -1.0)])
    view = _view(_mean(members), members=members, member_var=np.full((2, 3), 0.1))
    assert int(select(jnp.zeros(3), view, CIRCLE, _params(constraint, risk, kappa=100.0)).num_safe) == 2


def test_soft_prefers_the_candidate_whose_worst_member_is_safer():
    # equal means (x = 1.8 from the robot's 1.5): a wide pair of members and a tight one
    members = _members([(-0.3, 0.0), (0.9, 0.0)], [(0.2, 0.0), (0.4, 0.0)])
    view = _view(np.array([[0.3, 0.0, 0.0]] * 2, np.float32), members=members)
    assert int(select(FACING_OUT, view, CIRCLE, _params("soft", "mean")).index) == 0  # a tie: the first
    assert int(select(FACING_OUT, view, CIRCLE, _params("soft", WORST_MEMBER)).index) == 1
    assert int(select(FACING_OUT, view, CIRCLE, _params("soft", LCB)).index) == 1


@pytest.mark.parametrize("constraint", sorted(CONSTRAINTS))
def test_members_at_the_mean_judge_as_the_mean(constraint):
    # 64 random candidates whose members all end at the mean, with no predicted variance: every
    # risk measure passes the same candidates as the mean
    key = jax.random.key(3)
    local = jax.random.uniform(key, (64, 3), minval=-1.0, maxval=1.0)
    view = _view(local, members=np.repeat(np.asarray(local)[:, None], 4, axis=1))
    robot = jnp.array([0.9, -0.7, 0.4])
    masks = {}
    for risk in RISKS:
        sel = select(robot, view, CIRCLE, _params(constraint, risk, kappa=2.0))
        masks[risk] = int(sel.num_safe)
    assert masks["mean"] == masks[WORST_MEMBER] == masks[LCB]
    if constraint not in ("none", "soft"):
        assert 0 < masks["mean"] < 64  # the robot's pose leaves both kinds of candidates


def test_kappa_is_traced_and_the_risk_static():
    members = _members([(0.1, 0.0), (0.3, 0.0)])
    view = _view(_mean(members), members=members, member_var=np.full((1, 2), 0.04))
    select(FACING_OUT, view, CIRCLE, _params("minimal", LCB, kappa=1.0))
    compiled = compilations(select)
    select(FACING_OUT, view, CIRCLE, _params("minimal", LCB, kappa=2.0))
    assert compilations(select) == compiled
    select(FACING_OUT, view, CIRCLE, _params("minimal", WORST_MEMBER))
    assert compilations(select) == compiled + 1


def test_judged_refuses_the_mean():
    with pytest.raises(ValueError, match="mean"):
        judged(lambda p: p[0], jnp.zeros((1, 1, 2)), jnp.zeros((1, 1)), RiskParams("mean", jnp.float32(1.0)))


def test_the_risk_names_are_the_configs():
    import typing

    assert RISKS == typing.get_args(typing.get_type_hints(SelectionConfig)["risk"])
