"""The scripts in examples/: each runs with small sizes and prints or returns the values it promises.

They are loaded with :func:`runpy.run_path` and their ``main(argv)`` called in this process
(the sizes of :data:`tests.helpers.TINY`, so their programs come from the persistent cache);
the toy MAP-Elites script also runs as a script, the way its docstring tells a reader to.
"""

import math
import re
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from tests.helpers import TINY

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str) -> dict:
    import runpy

    return runpy.run_path(str(EXAMPLES / name))


def _reachable_cells(cells: int) -> int:
    """Grid cells of [-1, 1]^2 (cells per axis) that meet the unit disc: the arm's reachable set."""
    edges = np.linspace(-1.0, 1.0, cells + 1)
    lo, hi = edges[:-1], edges[1:]
    nearest = np.where(lo > 0, lo, np.where(hi < 0, hi, 0.0))  # coordinate of the cell nearest the origin
    return int(np.sum(nearest[:, None] ** 2 + nearest[None, :] ** 2 <= 1.0))


def test_map_elites_arm_fills_the_reachable_disc_and_its_scores_only_rise(capsys):
    out = _load("map_elites_arm.py")["main"](["--cells", "16", "--batch", "64", "--generations", "40"])
    qd_score, coverage = np.array(out["qd_score"]), np.array(out["coverage"])
    assert len(qd_score) == 41  # the initial archive, then every generation
    # elites are only ever replaced by fitter ones, and fitness + pi >= 0: nothing can decrease
    assert np.all(np.diff(qd_score) >= 0) and np.all(np.diff(coverage) >= 0)
    assert coverage[-1] > 4 * coverage[0]
    # an arm of length 1 reaches the unit disc only
    assert coverage[-1] * 16 * 16 <= _reachable_cells(16)
    assert coverage[-1] > 0.5 * _reachable_cells(16) / 256
    assert -math.pi <= out["max_fitness"][-1] <= 0.0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.match(rf"gen\s+40 QD-score\s+{qd_score[-1]:.2f}\s+coverage {coverage[-1]:.3f}", last), last


def test_map_elites_arm_runs_as_a_script():
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / "map_elites_arm.py"), "--cells", "8", "--batch", "32", "--generations", "10"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    scores = [float(m) for m in re.findall(r"QD-score\s+([\d.]+)", proc.stdout)]
    assert len(scores) == 6 and scores == sorted(scores) and scores[-1] > scores[0], proc.stdout


def test_imagination_trains_on_the_executed_gaits_and_predicts_candidates(capsys):
    gaits, candidates = 12, 4
    out = _load("imagination.py")["main"](["--gaits", str(gaits), "--candidates", str(candidates), *TINY])
    # 3 s gaits at 0.01 s control steps, model steps of 10 (TINY): 30 transitions a gait
    assert out["num_transitions"] == gaits * 30
    report = out["report"]
    assert report.num_train + report.num_holdout == gaits * 30
    assert report.best_loss < report.initial_loss
    assert out["valid"].all() and np.isfinite(out["predicted_end_pose"]).all()
    assert out["predicted_end_pose"].shape == out["real_end_pose"].shape == (candidates, 3)
    assert out["chosen"] == int(np.argmin(out["disagreement"]))
    assert out["still_error"] > 0.005  # the real gaits moved the robot
    printed = capsys.readouterr().out
    assert f"{gaits * 30} transitions in the buffer" in printed
    assert f"real {np.round(out['real_end_pose'][out['chosen']], 3)}" in printed
    assert f"model {out['model_error']:.3f} m, 'no motion' {out['still_error']:.3f} m" in printed


def test_custom_world_composes_the_zone_with_the_arena():
    example = _load("custom_world.py")
    from rfqd_jax import arenas
    from rfqd_jax.config import ArenaConfig

    arena = arenas.build_arena(ArenaConfig(radius=2.0), 0)
    zone = jnp.asarray([0.25, 0.0, 0.1, 0.6])
    distance = lambda *xy: float(example["composed_distance"](arena, zone, jnp.asarray(xy)))  # noqa: E731
    assert distance(0.25, 0.0) == pytest.approx(-0.1)  # the box's centre: 0.1 from its nearest face
    assert distance(0.0, 0.0) == pytest.approx(0.15)  # the start: the box is nearer than the circle
    assert distance(0.35 + 0.3, 0.6 + 0.4) == pytest.approx(0.5)  # off a corner: Euclidean
    assert distance(-2.5, 0.0) == pytest.approx(-0.5)  # outside the circle: the arena's piece
    gradient = example["distance_gradient"](arena, zone, jnp.zeros(2))
    np.testing.assert_allclose(gradient, [-1.0, 0.0])  # away from the box's near face


def test_custom_world_flags_zone_entries_and_rf_qd_recovers(capsys):
    # a zone from 3 cm ahead of the start: most behaviours enter it
    out = _load("custom_world.py")["main"](["--budget", "12", "--zone", "0.53", "0.0", "0.5", "1.5", *TINY])
    rows, log = out["rows"], out["log"]
    assert len(rows) == len(log) == 12
    assert any(entry["entered"] for entry in log)
    for i, (row, entry) in enumerate(zip(rows, log)):
        assert (row["x"], row["y"]) == pytest.approx((entry["x"], entry["y"]))
        assert row["collided"] == entry["entered"]  # no obstacles in the circle: only the zone flags
        assert entry["entered"] == (entry["closest"] <= 0.0)
        if entry["entered"]:
            assert row["status"] == "not_added"
            if i + 1 < len(rows) and row["num_filled"] > 0:
                assert rows[i + 1]["mode"] in ("recovery", "escape")
    assert out["counters"]["collisions"] == sum(entry["entered"] for entry in log)
    assert f"archive holds {int(rows[-1]['num_filled'])} gaits" in capsys.readouterr().out
