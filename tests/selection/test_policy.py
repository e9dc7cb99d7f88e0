"""The jitted selection policy end to end on hand-built arenas and candidate buffers."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.arenas import build_arena
from rfqd_jax.config import ArenaConfig, SelectionConfig, load_config
from rfqd_jax.selection.policy import CandidateView, SelectionParams, remove, select
from tests.helpers import compilations

CIRCLE = build_arena(ArenaConfig(kind="circle", radius=2.0), seed=0)

# Local moves: forward, backward, left, right (0.5 m each), as start-frame end poses.
MOVES = jnp.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, -0.5, 0.0]], jnp.float32)


def _params(constraint="gradient_contextual", beta=0.0, **weights):
    return SelectionParams.from_config(SelectionConfig(constraint=constraint, **weights), beta)


def _view(local, novelty=None, disagreement=None, mask=None, members=None, member_var=None):
    """A buffer of the local end poses (C, 3); its members' poses (C, E, 3) default to the mean alone."""
    local = jnp.asarray(local, jnp.float32)
    c = local.shape[0]
    members = local[:, None] if members is None else jnp.asarray(members, jnp.float32)
    return CandidateView(
        local_end_pose=local,
        disagreement=jnp.zeros(c) if disagreement is None else jnp.asarray(disagreement, jnp.float32),
        novelty=jnp.zeros(c) if novelty is None else jnp.asarray(novelty, jnp.float32),
        mask=jnp.ones(c, bool) if mask is None else jnp.asarray(mask),
        member_local_end_pose=members,
        member_position_var=jnp.zeros(members.shape[:2]) if member_var is None else jnp.asarray(member_var, jnp.float32),
    )


@pytest.mark.parametrize("yaw, inward", [(np.pi, 0), (0.0, 1), (np.pi / 2, 2), (-np.pi / 2, 3), (3 * np.pi, 0)])
def test_only_the_move_towards_the_centre_passes_near_the_border(yaw, inward):
    # Robot at (1.5, 0): eps = 0.25, gradient-contextual threshold 0.1875. Whichever local
    # move points along world -x passes; the inward one is given the LOWEST novelty.
    novelty = jnp.where(jnp.arange(4) == inward, 0.0, 1.0)
    sel = select(jnp.array([1.5, 0.0, yaw]), _view(MOVES, novelty=novelty), CIRCLE, _params())
    assert int(sel.index) == inward and not bool(sel.fallback) and int(sel.num_safe) == 1
    np.testing.assert_allclose(sel.end_pose[:2], [1.0, 0.0], atol=1e-6)
    assert float(sel.end_epsilon) == pytest.approx(0.5, abs=1e-6)


def test_forward_heads_in_only_when_facing_the_centre():
    forward = _view(MOVES[:1])
    facing = select(jnp.array([1.8, 0.0, np.pi]), forward, CIRCLE, _params("minimal"))
    away = select(jnp.array([1.8, 0.0, 0.0]), forward, CIRCLE, _params("minimal"))
    assert not bool(facing.fallback) and bool(away.fallback)
    np.testing.assert_allclose(facing.end_pose[:2], [1.3, 0.0], atol=1e-6)
    np.testing.assert_allclose(away.end_pose[:2], [2.3, 0.0], atol=1e-6)


def test_end_pose_is_composed_through_the_robot_pose():
    local = jnp.array([[0.5, 0.2, 0.3]])
    sel = select(jnp.array([0.1, -0.4, np.pi / 2]), _view(local), CIRCLE, _params("none"))
    np.testing.assert_allclose(sel.end_pose, [0.1 - 0.2, -0.4 + 0.5, np.pi / 2 + 0.3], atol=1e-6)


def test_at_the_centre_every_direction_passes_and_novelty_decides():
    novelty = jnp.array([0.1, 0.2, 0.9, 0.3])
    for yaw in (0.0, 1.0, -2.5):
        sel = select(jnp.array([0.0, 0.0, yaw]), _view(MOVES, novelty=novelty), CIRCLE, _params())
        assert int(sel.index) == 2 and int(sel.num_safe) == 4 and float(sel.score) == pytest.approx(1.0)


def test_masked_slots_never_win():
    novelty = jnp.array([5.0, 1.0, 0.0, 0.0])
    mask = jnp.array([False, True, True, True])
    sel = select(jnp.zeros(3), _view(MOVES, novelty=novelty, mask=mask), CIRCLE, _params("none"))
    assert int(sel.index) == 1 and int(sel.num_safe) == 3


def test_fallback_takes_the_safest_candidate_and_is_flagged():
    # At (1.9, 0) facing away: every candidate walks out; the shortest one is safest.
    local = jnp.array([[0.6, 0.0, 0.0], [0.2, 0.0, 0.0], [0.4, 0.3, 0.0], [0.05, 0.0, 0.0]])
    mask = jnp.array([True, True, True, False])  # the slot that would stay inside is empty
    sel = select(
        jnp.array([1.9, 0.0, 0.0]), _view(local, novelty=[1.0, 0.0, 0.5, 0.0], mask=mask), CIRCLE, _params("minimal")
    )
    assert bool(sel.fallback) and int(sel.num_safe) == 0
    assert int(sel.index) == 1 and sel.score == -jnp.inf
    assert float(sel.end_epsilon) == pytest.approx(-0.05, abs=1e-6)


def test_soft_trades_safety_against_novelty():
    # At (1.7, 0) facing away. Candidates: novel but ending outside (eps -0.15), dull and
    # safe (eps 0.7), and a compromise (novelty 0.6, eps 0.5).
    local = jnp.array([[0.6, 0.0, 0.0], [-1.1, 0.0, 0.0], [-0.7, 0.0, 0.0]])
    view = _view(local, novelty=[1.0, 0.0, 0.6])
    pose = jnp.array([1.7, 0.0, 0.0])
    assert int(select(pose, view, CIRCLE, _params("none")).index) == 0
    soft = select(pose, view, CIRCLE, _params("soft"))  # safety weight 0 -> 1 for soft
    assert int(soft.index) == 2 and float(soft.score) == pytest.approx(0.65 / 0.85 + 0.6, abs=1e-5)
    bold = select(pose, view, CIRCLE, _params("soft", novelty_weight=10.0))
    assert int(bold.index) == 0 and not bool(bold.fallback) and float(bold.end_epsilon) < 0


def test_beta_tightens_the_minimal_constraint():
    # From the centre, walking 1.8 m ends 0.2 m from the border: safe with beta 0, not with beta 0.3.
    view = _view(jnp.array([[1.8, 0.0, 0.0], [1.0, 0.0, 0.0]]), novelty=[1.0, 0.0])
    assert int(select(jnp.zeros(3), view, CIRCLE, _params("minimal")).index) == 0
    tight = select(jnp.zeros(3), view, CIRCLE, _params("minimal", beta=0.3))
    assert int(tight.index) == 1 and float(tight.end_epsilon) == pytest.approx(0.7 / 1.7, abs=1e-6)


def test_room_minimal_rejects_walking_into_a_column():
    room = build_arena(ArenaConfig(kind="room", columns=((1.0, 0.0),), column_radius=0.2), seed=0)
    view = _view(jnp.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]]), novelty=[1.0, 0.0])
    sel = select(jnp.array([0.5, 0.0, 0.0]), view, room, _params("minimal"))
    assert int(sel.index) == 1 and int(sel.num_safe) == 1


def test_remove_empties_one_slot():
    mask = remove(jnp.array([True, True, False, True]), jnp.int32(1))
    np.testing.assert_array_equal(mask, [True, False, False, True])


def test_select_does_not_recompile_for_new_values():
    view = _view(MOVES, novelty=[0.1, 0.2, 0.3, 0.4], disagreement=[1.0, 2.0, 3.0, 4.0])
    select(jnp.array([0.3, 0.2, 0.1]), view, CIRCLE, _params("minimal", beta=0.1, novelty_weight=1.0))
    compiled = compilations(select)
    other_arena = build_arena(ArenaConfig(kind="circle", radius=3.0), seed=0)
    other_view = dataclasses.replace(view, novelty=view.novelty[::-1], mask=jnp.array([True, False, True, True]))
    for pose, arena, params in [
        (jnp.array([-1.0, 0.5, 2.0]), CIRCLE, _params("minimal", beta=0.2, novelty_weight=-3.0)),
        (jnp.array([0.0, 0.0, 0.0]), other_arena, _params("minimal", safety_weight=1.0, disagreement_weight=-1.0)),
    ]:
        select(pose, other_view, arena, params)
    assert compilations(select) == compiled
    select(jnp.zeros(3), view, CIRCLE, _params("contextual"))  # a new static choice compiles once
    assert compilations(select) == compiled + 1


def test_unknown_constraint_is_refused_outside_jit():
    bad = dataclasses.replace(SelectionConfig(), constraint="maximal")
    with pytest.raises(ValueError, match="selection.constraint"):
        SelectionParams.from_config(bad, 0.0)


def _reference_select(pose, local, novelty, disagreement, mask, constraint, weights, beta, radius=2.0):
    """NumPy re-derivation on the circle (analytic gradient) of what ``select`` must return."""
    c, s_ = np.cos(pose[2]), np.sin(pose[2])
    end = pose[:2] + np.stack([c * local[:, 0] - s_ * local[:, 1], s_ * local[:, 0] + c * local[:, 1]], -1)
    eps = lambda p: (radius - np.linalg.norm(p, axis=-1) - beta) / (radius - beta)  # noqa: E731
    eps_s, eps_n = eps(pose[:2]), eps(end)
    grad = -pose[:2] / np.linalg.norm(pose[:2])
    move = end - pose[:2]
    cos = move @ grad / np.linalg.norm(move, axis=-1)
    ctx = eps_s * (1 - eps_s)
    passed = {
        "none": np.ones(len(end), bool),
        "soft": np.ones(len(end), bool),
        "minimal": eps_n > 0,
        "contextual": eps_n > ctx,
        "gradient_minimal": cos >= 0,
        "gradient_contextual": cos >= ctx,
    }[constraint] & mask
    if not passed.any():
        return int(np.argmax(np.where(mask, eps_n, -np.inf))), True

    def norm(v):
        lo, hi = v[passed].min(), v[passed].max()
        return (v - lo) / (hi - lo) if hi > lo else np.zeros_like(v)

    total = weights[0] * norm(eps_n) + weights[1] * norm(disagreement) + weights[2] * norm(novelty)
    return int(np.argmax(np.where(passed, total, -np.inf))), False


@pytest.mark.parametrize(
    "constraint", ["none", "soft", "minimal", "contextual", "gradient_minimal", "gradient_contextual"]
)
def test_select_matches_a_numpy_reference_on_random_buffers(constraint):
    rng = np.random.default_rng(7)
    fallbacks = 0
    for _ in range(20):
        r = rng.uniform(0.2, 1.95)
        a = rng.uniform(-np.pi, np.pi)
        pose = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(-np.pi, np.pi)], np.float32)
        local = rng.uniform(-0.8, 0.8, size=(32, 3)).astype(np.float32)
        novelty, disagreement = rng.uniform(size=32).astype(np.float32), rng.uniform(size=32).astype(np.float32)
        mask = rng.uniform(size=32) < 0.7
        weights = tuple(rng.choice([-1.0, 0.0, 0.5, 1.0], size=3))
        beta = float(rng.choice([0.0, 0.2]))
        params = _params(
            constraint, beta, safety_weight=weights[0], disagreement_weight=weights[1], novelty_weight=weights[2]
        )
        sel = select(jnp.asarray(pose), _view(local, novelty, disagreement, mask), CIRCLE, params)
        effective = (float(params.weights.safety), weights[1], weights[2])
        expected = _reference_select(
            pose.astype(np.float64), local, novelty, disagreement, mask, constraint, effective, beta
        )
        assert (int(sel.index), bool(sel.fallback)) == expected
        fallbacks += expected[1]
    assert fallbacks < 20


@pytest.mark.parametrize("constraint", ["minimal", "gradient_contextual", "soft"])
def test_a_prioritisation_by_name_selects_as_its_weights(constraint):
    """Each ``selection.priority`` name picks, on the random buffers above, what its weights pick
    (bit for bit: same slot, same score) and what the NumPy reference derives from those weights."""
    paper = {
        "novelty": (0.0, 0.0, 1.0),
        "high_disagreement": (0.0, 1.0, 0.0),
        "low_disagreement": (0.0, -1.0, 0.0),
        "safety": (1.0, 0.0, 0.0),
        "safety_low_disagreement": (1.0, -1.0, 0.0),
    }
    rng = np.random.default_rng(11)
    picks = []
    for _ in range(8):
        r, a = rng.uniform(0.2, 1.9), rng.uniform(-np.pi, np.pi)
        pose = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(-np.pi, np.pi)], np.float32)
        local = rng.uniform(-0.8, 0.8, size=(32, 3)).astype(np.float32)
        novelty, disagreement = rng.uniform(size=32).astype(np.float32), rng.uniform(size=32).astype(np.float32)
        mask = rng.uniform(size=32) < 0.7
        view = _view(local, novelty, disagreement, mask)
        chosen = []
        for name, (safety, dis, nov) in paper.items():
            by_name = SelectionParams.from_config(
                load_config(overrides=[f"selection.constraint={constraint}", f"selection.priority={name}"]).selection, 0.1
            )
            by_weights = _params(constraint, 0.1, safety_weight=safety, disagreement_weight=dis, novelty_weight=nov)
            named = select(jnp.asarray(pose), view, CIRCLE, by_name)
            weighted = select(jnp.asarray(pose), view, CIRCLE, by_weights)
            assert int(named.index) == int(weighted.index) and bool(named.fallback) == bool(weighted.fallback)
            np.testing.assert_array_equal(np.asarray(named.score), np.asarray(weighted.score))
            effective = (float(by_name.weights.safety), dis, nov)  # soft adds safety where it is 0
            reference = _reference_select(pose.astype(np.float64), local, novelty, disagreement, mask, constraint, effective, 0.1)
            assert (int(named.index), bool(named.fallback)) == reference
            chosen.append(int(named.index))
        picks.append(chosen)
    # the names do choose differently: on most buffers at least three distinct slots among the five
    assert sum(len(set(c)) >= 3 for c in picks) >= 6, picks
