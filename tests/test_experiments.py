"""The experiment scripts run end to end on a tiny budget and write their tables and figures."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
TINY = [
    "loop.random_init=6", "loop.retrain_every=6", "model.hidden_sizes=[16,16]", "model.model_step=10",
    "model.max_epochs=3", "imagination.batch_size=16", "imagination.num_added=4", "imagination.max_generations=2",
    "imagination.candidate_capacity=8",
]


@pytest.mark.slow
def test_table1_script_writes_table_csv_and_figures(tmp_path):
    cmd = [sys.executable, "table1.py", "--budget", "10", "--seeds", "2", "--jobs", "2", "--runs", str(tmp_path / "runs"),
           "--results", str(tmp_path / "results"), "--tag", "_t", *TINY]
    proc = subprocess.run(cmd, cwd=EXPERIMENTS, capture_output=True, text=True, timeout=900, env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = tmp_path / "results"
    table = (results / "table1_t.md").read_text()
    for label in ("Vanilla-QD", "DA-QD", "RF-QD", "54.0 ± 4.2"):
        assert label in table
    rows = list(csv.DictReader((results / "table1_t.csv").open()))
    assert len(rows) == 6 and {r["variant"] for r in rows} == {"vanilla_qd", "da_qd", "rf_qd"}
    assert all(float(r["qd_score"]) > 0 for r in rows)
    for name in ("fig_trajectory_t.png", "fig_baselines_performance_t.png"):
        assert (results / name).stat().st_size > 10_000
    logs = sorted((tmp_path / "runs").rglob("metrics.csv"))
    stamps = [p.stat().st_mtime_ns for p in logs]
    again = subprocess.run(cmd, cwd=EXPERIMENTS, capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert again.returncode == 0 and len(logs) == 6
    assert [p.stat().st_mtime_ns for p in logs] == stamps  # finished runs are reused, not run again
