"""The log rows' record of what the model predicted for each executed candidate, on a real run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfqd_jax.algorithms.rows import PREDICTED
from rfqd_jax.algorithms.runner import Runner
from rfqd_jax.arenas import build_arena, signed_distance
from rfqd_jax.config import load_config
from tests.helpers import SMALL_CIRCLE, TINY

BETA = 0.1


@pytest.fixture(scope="module")
def rows() -> list[dict]:
    """RF-QD for 60 evaluations in the small circle, minimal constraint judged at the worst member."""
    config = load_config(
        overrides=[
            *TINY, *SMALL_CIRCLE, f"arena.beta={BETA}", "loop.algorithm=rf_qd", "loop.budget=60",
            "selection.constraint=minimal", "selection.risk=worst_member",
        ]
    )
    runner = Runner(config)
    rows = []
    while not runner.done:
        rows += runner.step()
    return rows


def test_every_executed_candidate_logs_its_predictions_and_nothing_else_does(rows):
    candidates = [r for r in rows if r["mode"] == "candidate"]
    assert len(candidates) >= 10, [r["mode"] for r in rows]
    for row in rows:
        if row["mode"] == "candidate":
            assert all(math.isfinite(row[name]) for name in PREDICTED), row
            assert row["passed"] is (row["passing_candidates"] > 0)
        else:
            assert all(row[name] is None for name in PREDICTED), row
            assert row["passed"] is None or row["mode"] == "recovery"  # a recovery at a fallback selected first


def test_the_predicted_distances_are_those_of_the_predicted_positions(rows):
    arena = build_arena(load_config(overrides=SMALL_CIRCLE).arena, seed=0)
    for row in (r for r in rows if r["mode"] == "candidate"):
        for name in ("predicted", "predicted_worst", "predicted_settled"):
            xy = np.array([row[f"{name}_x"], row[f"{name}_y"]], np.float32)
            assert row[f"{name}_end_distance"] == pytest.approx(float(signed_distance(arena, xy)), abs=1e-5)
        # the circle's signed distance is concave: the members' mean ends at least as far in as the worst member
        assert row["predicted_end_distance"] >= row["predicted_worst_end_distance"] - 1e-6


def test_a_passing_candidate_kept_every_member_beta_inside(rows):
    # minimal constraint judged at the worst member: every member's eps > 0, i.e. its end beta inside
    passed = [r for r in rows if r["passed"]]
    assert passed
    assert all(r["predicted_worst_end_distance"] > BETA - 1e-6 for r in passed)


def test_the_settled_prediction_moves_with_the_measured_start(rows):
    # the mean composed at the measured gait start, against the pose it was chosen at (the last end)
    pairs = [(a, b) for a, b in zip(rows, rows[1:]) if b["mode"] == "candidate" and not a["reset"]]
    assert pairs
    moves = []
    for before, row in pairs:
        shift = math.dist((row["start_x"], row["start_y"]), (before["x"], before["y"]))
        reach = math.dist((row["predicted_x"], row["predicted_y"]), (before["x"], before["y"]))
        moved = math.dist((row["predicted_settled_x"], row["predicted_settled_y"]), (row["predicted_x"], row["predicted_y"]))
        assert moved <= shift + 2 * reach + 1e-5  # the start's shift plus its turn acting on the predicted move
        moves.append(moved)
    assert max(moves) > 0
