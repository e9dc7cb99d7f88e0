"""The run's figures: each behaviour's stored torso path, start and end markers, labelled axes,
and counters that stay visible where they are equal."""

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from rfqd_jax import arenas, plots
from rfqd_jax.config import ArenaConfig
from rfqd_jax.torso_path import encode_path

ARENA = arenas.build_arena(ArenaConfig(radius=1.0), seed=0)


def _row(evaluation: int, mode: str, path: np.ndarray | None, reset: bool = False, **counters: int) -> dict:
    """A metrics row of a behaviour along ``path`` (P, 2); None: a row logged before the path column."""
    start, end = (path[0], path[-1]) if path is not None else (np.array([0.3, -0.2]), np.array([0.5, 0.1]))
    row = {"evaluation": evaluation, "mode": mode, "reset": reset, "start_x": start[0], "start_y": start[1], "x": end[0], "y": end[1]}
    if path is not None:
        row["path"] = encode_path(path)
    return {**row, **counters}


def _arc(a0: float, a1: float) -> np.ndarray:
    """12 points (12, 2) along the unit-radius arc from angle ``a0`` to ``a1``, halved in size."""
    angles = np.linspace(a0, a1, 12)
    return np.float32(0.5 * np.stack([np.cos(angles), np.sin(angles)], -1))


def test_trajectory_draws_each_behaviours_stored_path_and_marks_start_and_end():
    rows = [
        _row(1, "random", _arc(0.0, 1.0)),
        _row(2, "candidate", _arc(1.0, 2.0)),
        _row(3, "recovery", _arc(2.0, 3.0), reset=True),
        _row(4, "candidate", None),  # an older log's row: its straight segment
    ]
    fig, ax = plt.subplots()
    plots.draw_trajectory(ax, rows, ARENA, "run")
    lines = {c.get_label(): c.get_segments() for c in ax.collections if isinstance(c, LineCollection)}
    assert set(lines) == {"random", "candidate", "recovery"}
    np.testing.assert_array_equal(lines["random"][0], _arc(0.0, 1.0))
    np.testing.assert_array_equal(lines["recovery"][0], _arc(2.0, 3.0))
    np.testing.assert_array_equal(lines["candidate"][0], _arc(1.0, 2.0))
    np.testing.assert_allclose(lines["candidate"][1], [[0.3, -0.2], [0.5, 0.1]])
    markers = {line.get_label(): np.array(line.get_xydata()) for line in ax.lines}
    np.testing.assert_array_equal(markers["start"], _arc(0.0, 1.0)[:1])  # the run's first start ...
    np.testing.assert_allclose(markers["end"], [[0.5, 0.1]])  # ... and its last end
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", "y (m)")
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == ["random", "candidate", "recovery", "reset", "start", "end"]
    plt.close(fig)


def test_curves_keep_steps_outside_and_recovery_steps_apart_and_label_every_axis():
    """Every step outside recovered in one move: the two counters are equal at every evaluation,
    so they are drawn in panels of their own; within a panel no two counters share a style."""
    rows = [
        _row(e, "candidate", None, qd_score=float(e), coverage=e / 100, steps_outside=e // 3, recovery_steps=e // 3,
             resets=0, collisions=0, falls=0, fallbacks=e // 4)
        for e in range(1, 21)
    ]
    fig = plots.draw_curves(rows)
    axes = fig.axes
    by_label = {line.get_label(): (ax, line) for ax in axes for line in ax.lines}
    assert by_label["steps outside"][0] is not by_label["recovery steps"][0]
    np.testing.assert_array_equal(by_label["steps outside"][1].get_ydata(), by_label["recovery steps"][1].get_ydata())
    for ax in axes[2:]:
        styles = [(line.get_color(), line.get_linestyle(), line.get_marker()) for line in ax.lines]
        assert len(styles) == len(set(styles)) and all(marker not in ("", "None") for _, _, marker in styles)
    assert set(by_label) >= {"steps outside", "resets", "collisions", "falls", "recovery steps", "fallbacks"}
    assert [ax.get_xlabel() for ax in axes] == ["real evaluations"] * 4
    assert [ax.get_ylabel() for ax in axes] == ["QD-score (sum of fitness + π)", "coverage (% of cells)", "cumulative count", "cumulative count"]
    plt.close(fig)


def test_curves_leave_out_a_counter_an_older_log_lacks(tmp_path):
    rows = [_row(e, "random", None, qd_score=1.0, coverage=0.1, steps_outside=0, recovery_steps=0, resets=e) for e in (1, 2)]
    plots.curves(rows, tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 0
    labels = {line.get_label() for ax in plots.draw_curves(rows).axes for line in ax.lines}
    assert {label for label in labels if not label.startswith("_")} == {"steps outside", "resets", "recovery steps"}
    plt.close("all")
