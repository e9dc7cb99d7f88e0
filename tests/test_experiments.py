"""The experiment scripts run end to end on a tiny budget and write their tables and figures."""

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import TINY

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _sweep(script: str, tmp: Path, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    """An experiment script with its runs in ``tmp/runs``, its tables in ``tmp/results`` (tag ``_t``)."""
    cmd = [sys.executable, script, "--runs", str(tmp / "runs"), "--results", str(tmp / "results"), "--tag", "_t", *args]
    return subprocess.run(cmd, cwd=EXPERIMENTS, capture_output=True, text=True, timeout=timeout, env=dict(os.environ))


def _table1(tmp: Path, *extra: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return _sweep("table1.py", tmp, "--budget", "10", "--seeds", "2", "--jobs", "2", *extra, *TINY, timeout=timeout)


@pytest.fixture(scope="module")
def per_seed_sweep(tmp_path_factory) -> Path:
    """table1.py with one process per (variant, seed)."""
    tmp = tmp_path_factory.mktemp("per_seed")
    proc = _table1(tmp, "--one-process-per-seed")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return tmp


@pytest.mark.slow
def test_table1_script_writes_table_csv_and_figures(per_seed_sweep):
    tmp_path = per_seed_sweep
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
    again = _table1(tmp_path, "--one-process-per-seed", timeout=300)
    assert again.returncode == 0 and len(logs) == 6
    assert [p.stat().st_mtime_ns for p in logs] == stamps  # finished runs are reused, not run again


def _files(runs: Path) -> set[str]:
    return {str(p.relative_to(runs)) for p in runs.rglob("*") if p.is_file() and "tensorboard" not in p.parts}


@pytest.mark.slow
def test_table1_seeds_in_one_process_give_the_per_seed_layout_and_table(per_seed_sweep, tmp_path):
    """By default one process per variant: the same run files and the same table as per-seed processes."""
    proc = _table1(tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "finished vanilla_qd seeds 0, 1" in proc.stdout
    per_seed, batched = per_seed_sweep / "runs", tmp_path / "runs"
    per_seed_files = {f for f in _files(per_seed) if "/checkpoints/" not in f}
    extra = _files(batched) - per_seed_files
    assert all(f.split("/")[-1] in ("config.yaml", "seeds.yaml") or "/checkpoints/" in f for f in extra), extra
    assert per_seed_files <= _files(batched)
    for seed in (0, 1):  # Vanilla-QD has no model: its batched logs are the per-seed ones byte for byte
        log = Path("table1_t", "vanilla_qd", f"seed{seed}", "metrics.csv")
        assert (batched / log).read_text() == (per_seed / log).read_text()
    for name in ("table1_t.md", "table1_t.csv"):
        assert (tmp_path / "results" / name).read_text() == (per_seed_sweep / "results" / name).read_text()
    logs = sorted(batched.rglob("metrics.csv"))
    stamps = [p.stat().st_mtime_ns for p in logs]
    again = _table1(tmp_path, timeout=300)
    assert again.returncode == 0 and len(logs) == 6
    assert [p.stat().st_mtime_ns for p in logs] == stamps


def test_a_stopped_run_is_not_taken_for_a_finished_one(tmp_path, monkeypatch):
    """A run stopped by SIGTERM writes its archive too; only its log says it is not done."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from common import finished

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    assert not finished(run_dir, 3)
    (run_dir / "metrics.csv").write_text("evaluation,x\n1,0.5\n2,0.25\n")
    (run_dir / "archive.npz").write_bytes(b"")
    assert not finished(run_dir, 3) and finished(run_dir, 2)


def test_a_subset_flag_keeps_the_order_given_and_each_name_once(monkeypatch, capsys):
    """``add_subset``: names in the order given, a repeated one once, the default all, an unknown one exit 2."""
    import argparse

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from common import add_subset

    parser = argparse.ArgumentParser()
    add_subset(parser, "--constraints", ("minimal", "soft", "contextual"), "constraint")
    assert parser.parse_args([]).constraints == ["minimal", "soft", "contextual"]
    assert parser.parse_args(["--constraints", "soft,minimal,soft"]).constraints == ["soft", "minimal"]
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--constraints", "soft,hard"])
    assert exit_.value.code == 2
    assert "no such constraint hard; allowed: minimal, soft, contextual" in capsys.readouterr().err


def test_the_scripts_name_the_papers_prioritisations_and_their_runs_get_its_weights(monkeypatch):
    """Each variant's ``selection.priority`` resolves to the weights written out below, the ones the
    sweeps' run directories hold (so they are read and resumed as the same config)."""
    from rfqd_jax.config import load_config

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    import emitters
    import policy_comparison

    weights = {  # (safety, disagreement, novelty)
        "novelty": (0.0, 0.0, 1.0), "high_disagreement": (0.0, 1.0, 0.0), "low_disagreement": (0.0, -1.0, 0.0),
        "safety": (1.0, 0.0, 0.0), "safety_low_disagreement": (1.0, -1.0, 0.0),
    }
    assert policy_comparison.PRIORITIES == tuple(weights) and emitters.PRIORITIES == tuple(weights)[:3]
    configs = EXPERIMENTS / "configs"
    for script, first in [(policy_comparison, "soft"), (emitters, "cma_max_disagreement")]:
        for name in script.PRIORITIES:
            selection = load_config(configs / f"{script.__name__}.yaml", script._overrides(first, name)).selection
            assert (selection.safety_weight, selection.disagreement_weight, selection.novelty_weight) == weights[name]
    for config, name in [("table1", "novelty"), ("rooms", "safety_low_disagreement"), ("policy_comparison", "novelty")]:
        selection = load_config(configs / f"{config}.yaml").selection
        assert (selection.safety_weight, selection.disagreement_weight, selection.novelty_weight) == weights[name]


def test_the_pool_takes_the_runs_seed_by_seed_across_variants(tmp_path, monkeypatch):
    """``run_grid`` hands seed 0 of every variant to the pool before any seed 1 (batched jobs per variant)."""
    import argparse
    import concurrent.futures as futures
    import contextlib

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    import common

    submitted = []

    @contextlib.contextmanager
    def recording_pool(jobs):
        def submit(job, *args):
            submitted.append(Path(args[-1] if job is common._run_one else args[-2]).relative_to(tmp_path / "runs" / "table1_t"))
            done = futures.Future()
            done.set_result(None)
            return done

        yield submit

    monkeypatch.setattr(common, "_worker_pool", recording_pool)
    variants = {"vanilla_qd": [], "da_qd": [], "rf_qd": []}
    for batched in (False, True):
        submitted.clear()
        args = argparse.Namespace(run_only=None, seeds=2, runs=tmp_path / "runs", tag="_t", overrides=[], budget=10,
                                  batched=batched, jobs=2, results=tmp_path / "results")
        common.run_grid(Path("configs/table1.yaml"), variants, args)
        expected = [Path(v, f"seed{s}") for s in (0, 1) for v in variants] if not batched else [Path(v) for v in variants]
        assert submitted == expected


def test_the_disagreement_curve_averages_only_steps_that_carry_one(monkeypatch):
    """Zeros (steps without a candidate) and the convolution's padding do not pull the mean down."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    import numpy as np
    from emitters import _moving_mean

    values = np.array([0.0, 2.0, 2.0, 0.0, 4.0, 4.0, 4.0])
    got = _moving_mean(values, values > 0, 3)
    np.testing.assert_allclose(got, [2.0, 2.0, 2.0, 3.0, 4.0, 4.0, 4.0])
    assert np.isnan(_moving_mean(np.zeros(4), np.zeros(4, bool), 3)).all()


@pytest.mark.slow
def test_a_larger_budget_extends_the_finished_runs_and_another_config_is_refused(per_seed_sweep):
    """Runs of budget 10 go on to 12 (resumed, not begun again), only the seeds asked for; other settings are one line each, exit 2."""
    refused = _table1(per_seed_sweep, "--budget", "12", "--seeds", "1", "selection.novelty_weight=0.5", timeout=600)
    assert refused.returncode == 2, refused.stderr[-2000:]
    assert "error: vanilla_qd seed 0: the run was started with a different config (changed: selection.novelty_weight)" in refused.stderr
    assert "Traceback" not in refused.stderr
    logs = sorted((per_seed_sweep / "runs").rglob("metrics.csv"))
    assert len(logs) == 6
    first_ten = [log.read_text().splitlines() for log in logs]
    table_at_ten = (per_seed_sweep / "results" / "table1_t.csv").read_text()
    extended = _table1(per_seed_sweep, "--budget", "12", "--seeds", "1", timeout=600)  # seed 0 of each variant
    assert extended.returncode == 0, extended.stderr[-2000:]
    assert extended.stdout.count("at evaluation 10") == 3
    for log, before in zip(logs, first_ten):
        assert log.read_text().splitlines()[:11] == before  # header and evaluations 1-10 as they were
        last = 12 if log.parent.name == "seed0" else 10  # seed 1 was not asked for
        assert [row["evaluation"] for row in csv.DictReader(log.open())] == [str(e) for e in range(1, last + 1)]
    # the table of the smaller budget, from the same (now longer) runs, reads their evaluation 10
    again = _table1(per_seed_sweep, "--budget", "10", timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert (per_seed_sweep / "results" / "table1_t.csv").read_text() == table_at_ten


def test_run_only_runs_those_variants_and_no_table_and_names_the_allowed_ones(tmp_path):
    """A sweep split over machines: --run-only runs the named variants' seeds and stops before the tables."""
    ran = _table1(tmp_path, "--seeds", "1", "--run-only", "vanilla_qd", timeout=600)
    assert ran.returncode == 0, ran.stderr[-2000:]
    assert [p.parent.parent.name for p in (tmp_path / "runs").rglob("metrics.csv")] == ["vanilla_qd"]
    assert not (tmp_path / "results").exists()
    wrong = _table1(tmp_path, "--run-only", "rf_qd,rfqd", timeout=120)
    assert wrong.returncode != 0 and "Traceback" not in wrong.stderr
    assert "--run-only rfqd: no such variant; allowed: vanilla_qd, da_qd, rf_qd" in wrong.stderr


def _lay_out(per_seed_sweep: Path, runs: Path, variants: dict[str, str]) -> dict[str, list[dict[str, str]]]:
    """Table 1's finished seed-0 runs copied as ``variants`` (name: Table 1 variant) under ``runs``,
    so that a script reads real run files instead of running; returns each copy's rows up to evaluation 10."""
    rows = {}
    for name, source in variants.items():
        run = per_seed_sweep / "runs" / "table1_t" / source / "seed0"
        shutil.copytree(run, runs / name / "seed0", ignore=shutil.ignore_patterns("tensorboard", "checkpoints", "*.png"))
        rows[name] = [r for r in csv.DictReader((run / "metrics.csv").open()) if int(r["evaluation"]) <= 10]
    return rows


@pytest.mark.slow
def test_rooms_tables_and_figures_read_every_algorithm_and_room(per_seed_sweep, tmp_path):
    """rooms.py: one row per (algorithm, columns) run at the budget, the QD-score figure and the examples figure."""
    variants = {f"{alg}-{n}": "rf_qd" if alg == "rf_qd" else "da_qd" for alg in ("rf_qd", "da_qd", "naive_da_qd") for n in (0, 5, 10, 15)}
    rows = _lay_out(per_seed_sweep, tmp_path / "runs" / "rooms_t", variants)
    proc = _sweep("rooms.py", tmp_path, "--budget", "10", "--seeds", "1", timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "finished" not in proc.stdout  # read, not run again
    table = list(csv.DictReader((tmp_path / "results" / "rooms_t.csv").open()))
    assert [(f"{r['algorithm']}-{r['columns']}", float(r["qd_score"]), float(r["resets"])) for r in table] == [
        (name, float(rows[name][-1]["qd_score"]), float(rows[name][-1]["resets"])) for name in variants
    ]
    assert len((tmp_path / "results" / "rooms_t.md").read_text().splitlines()) == 2 + 12
    for figure in ("rooms_qd_scores_t.png", "rooms_examples_t.png"):
        assert (tmp_path / "results" / figure).stat().st_size > 10_000


@pytest.mark.slow
def test_policy_comparison_table_and_figure_read_every_constraint_and_prioritisation(per_seed_sweep, tmp_path, monkeypatch):
    """policy_comparison.py: one row per (constraint, prioritisation) run at the budget, and the figure;
    ``--constraints`` and ``--priorities`` read only those variants' runs."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from common import exits_after_fallback
    from policy_comparison import CONSTRAINTS, PRIORITIES

    variants = {f"{c}-{p}": "rf_qd" for c in CONSTRAINTS for p in PRIORITIES}
    rows = _lay_out(per_seed_sweep, tmp_path / "runs" / "policy_comparison_t", variants)
    proc = _sweep("policy_comparison.py", tmp_path, "--budget", "10", "--seeds", "1", timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "finished" not in proc.stdout
    table = list(csv.DictReader((tmp_path / "results" / "policy_comparison_t.csv").open()))
    keys = ("coverage", "recovery_steps", "steps_outside", "fallbacks", "refills", "fallback_refills", "qd_score")
    assert [(f"{r['constraint']}-{r['priority']}", *(float(r[k]) for k in keys)) for r in table] == [
        (name, *(float(rows[name][-1][k]) for k in keys)) for name in variants
    ]
    exits = exits_after_fallback(per_seed_sweep / "runs" / "table1_t" / "rf_qd" / "seed0", 10)
    assert [float(r["exits_after_fallback"]) for r in table] == [exits] * 25
    assert len((tmp_path / "results" / "policy_comparison_t.md").read_text().splitlines()) == 2 + 25
    assert (tmp_path / "results" / "policy_comparison_t.png").stat().st_size > 10_000
    subset = ["--constraints", "soft,minimal", "--priorities", "safety,novelty"]
    part = _sweep("policy_comparison.py", tmp_path, "--budget", "10", "--seeds", "1", *subset, timeout=300)
    assert part.returncode == 0, part.stderr[-2000:]
    table = list(csv.DictReader((tmp_path / "results" / "policy_comparison_t.csv").open()))
    assert [(r["constraint"], r["priority"]) for r in table] == [  # in the flags' order
        ("soft", "safety"), ("soft", "novelty"), ("minimal", "safety"), ("minimal", "novelty")
    ]
    for flag, name, allowed in [("--priorities", "prioritisation", list(PRIORITIES)), ("--constraints", "constraint", CONSTRAINTS)]:
        wrong = _sweep("policy_comparison.py", tmp_path, flag, f"{allowed[0]},curiosity", timeout=300)
        assert wrong.returncode == 2 and "Traceback" not in wrong.stderr
        assert f"no such {name} curiosity; allowed: {', '.join(allowed)}" in wrong.stderr


def test_policy_comparison_from_csv_joins_parts_run_apart_and_refuses_a_conflict_or_a_gap(tmp_path):
    """``--from-csv``: the committed 1,000-evaluation tables of two parts of the sweep (their shared novelty
    rows agree) as one table in the flags' order; a file that contradicts a seed, a configuration
    short of ``--seeds``, or a file that is not such a CSV exits naming it and writes nothing."""
    results = EXPERIMENTS / "results"
    parts = [results / "policy_comparison_cpu1000.csv", results / "policy_comparison_cpu1000_safety.csv"]
    given = {}
    for part in parts:
        for row in csv.DictReader(part.open()):
            given[(row["constraint"], row["priority"], row["seed"])] = row
    subset = ["--constraints", "soft,gradient_contextual", "--priorities", "safety,novelty", "--from-csv"]
    proc = _sweep("policy_comparison.py", tmp_path, *subset, *map(str, parts), timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = list(csv.DictReader((tmp_path / "results" / "policy_comparison_t.csv").open()))
    assert [(r["constraint"], r["priority"]) for r in table[::10]] == [
        ("soft", "safety"), ("soft", "novelty"), ("gradient_contextual", "safety"), ("gradient_contextual", "novelty")
    ]
    later = ("exits_after_fallback", "refills", "fallback_refills", "qd_score")  # columns these older files lack
    assert [{k: v for k, v in r.items() if k not in later} for r in table] == [given[(r["constraint"], r["priority"], r["seed"])] for r in table]
    assert {r[k] for r in table for k in later} == {"nan"}
    assert "| n/a | n/a | n/a |\n" in (tmp_path / "results" / "policy_comparison_t.md").read_text()
    assert not (tmp_path / "runs").exists()
    assert (tmp_path / "results" / "policy_comparison_t.png").stat().st_size > 10_000

    newer = tmp_path / "newer.csv"  # a later run of some seeds, with the later columns
    given_rows = list(csv.DictReader(parts[0].open()))[:3]
    with newer.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=[*given_rows[0], *later])
        writer.writeheader()
        writer.writerows({**r, **{k: "7.0" for k in later}} for r in given_rows)
    joined = _sweep("policy_comparison.py", tmp_path / "joined", "--priorities", "novelty", "--from-csv", str(parts[0]), str(newer), timeout=300)
    assert joined.returncode == 0, joined.stderr[-2000:]
    table = list(csv.DictReader((tmp_path / "joined" / "results" / "policy_comparison_t.csv").open()))
    assert [r["qd_score"] for r in table[:4]] == ["7.0", "7.0", "7.0", "nan"]  # the later file fills the older one's gaps

    rows = list(csv.DictReader(parts[1].open()))
    rows[3]["recovery_steps"] = "99.0"  # gradient_contextual / novelty / seed 3
    edited = tmp_path / "edited.csv"
    with edited.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "conflict"
    conflict = _sweep("policy_comparison.py", out, "--from-csv", str(parts[0]), str(edited), timeout=300)
    assert conflict.returncode != 0 and "Traceback" not in conflict.stderr
    assert f"{edited} and {parts[0]} disagree on gradient_contextual/novelty/3" in conflict.stderr
    gap = _sweep("policy_comparison.py", out, "--priorities", "novelty,safety", "--from-csv", str(parts[0]), timeout=300)
    assert gap.returncode != 0 and "Traceback" not in gap.stderr
    assert "no row of minimal-safety seed 0, 1, 2, 3, 4, 5, 6, 7, 8, 9" in gap.stderr
    for wrong in [tmp_path / "missing.csv", results / "table1_gpu8000.csv"]:  # absent; another script's
        unread = _sweep("policy_comparison.py", out, "--from-csv", str(parts[0]), str(wrong), timeout=300)
        assert unread.returncode != 0 and "Traceback" not in unread.stderr
        assert f"error: {wrong} is not a per-seed CSV of this script" in unread.stderr
    assert not (out / "results").exists()


def test_mann_whitney_compares_two_per_seed_csvs_per_configuration_and_pooled(tmp_path):
    """mann_whitney.py on the committed refill runs at 1,000 x 10: the numbers RESULTS.md
    quotes; columns an older CSV lacks are left out; a file that is not such a CSV exits naming it."""
    results = EXPERIMENTS / "results"
    refill, norefill = results / "policy_comparison_cpu1000_refill.csv", results / "policy_comparison_cpu1000_norefill.csv"
    out = tmp_path / "refill.md"
    proc = subprocess.run([sys.executable, "mann_whitney.py", str(refill), str(norefill), "--out", str(out)],
                          cwd=EXPERIMENTS, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = {tuple(cell.strip() for cell in line.split("|")[1:3]): line for line in out.read_text().splitlines()}
    assert rows[("pooled", "recovery_steps")].endswith("| 7.7 ± 9.1 (4.5) | 17.9 ± 10.3 (16.5) | 0.003 |")
    assert rows[("gradient_contextual-novelty", "recovery_steps")].endswith("| 0.027 |")
    assert rows[("pooled", "coverage (%)")].startswith("| pooled | coverage (%) | 4.8 ± 0.9")
    assert ("pooled", "exits_after_fallback") in rows and out.read_text() == proc.stdout
    older = subprocess.run([sys.executable, "mann_whitney.py", str(results / "policy_comparison_cpu1000.csv"), str(norefill)],
                           cwd=EXPERIMENTS, capture_output=True, text=True, timeout=300)
    assert older.returncode == 0, older.stderr[-2000:]
    assert "| pooled | fallbacks |" in older.stdout and "exits_after_fallback" not in older.stdout
    wrong = subprocess.run([sys.executable, "mann_whitney.py", str(results / "table1_gpu8000.csv"), str(norefill)],
                           cwd=EXPERIMENTS, capture_output=True, text=True, timeout=300)
    assert wrong.returncode != 0 and "Traceback" not in wrong.stderr
    assert "table1_gpu8000.csv is not a per-seed CSV of policy_comparison.py" in wrong.stderr


def _workers(pid: int) -> list[int]:
    """The spawned pool workers among process ``pid``'s children (Linux /proc)."""
    children = Path(f"/proc/{pid}/task/{pid}/children")
    pids = [int(c) for c in children.read_text().split()] if children.exists() else []
    return [c for c in pids if b"--multiprocessing-fork" in _cmdline(c)]


def _cmdline(pid: int) -> bytes:
    """The command line of process ``pid`` (empty once it is gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (exists and is not a zombie)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads child processes from Linux /proc")
def test_a_sigterm_to_the_script_stops_its_runs_too(tmp_path):
    """Killing an experiment script (not its process group) ends the runs its pool spawned, and none of
    the runs still waiting for a worker starts (4 runs, 2 workers: the pool has one queued already)."""
    cmd = [sys.executable, "table1.py", "--budget", "100000", "--seeds", "4", "--jobs", "2", "--run-only", "rf_qd",
           "--one-process-per-seed", "--runs", str(tmp_path / "runs"), *TINY]
    err = tmp_path / "stderr.txt"  # a file, not a pipe: workers left running would hold a pipe open
    with err.open("w") as stderr:
        script = subprocess.Popen(cmd, cwd=EXPERIMENTS, stdout=subprocess.DEVNULL, stderr=stderr)
    workers: list[int] = []

    def logging_runs() -> list[Path]:
        return [log for log in (tmp_path / "runs").rglob("metrics.csv") if len(log.read_text().splitlines()) > 1]

    try:
        for _ in range(1800):  # until both workers' runs are in their loops, with train's signal handler
            workers = _workers(script.pid)
            if len(logging_runs()) == 2 or script.poll() is not None:
                break
            time.sleep(0.1)
        assert len(workers) == 2 and len(logging_runs()) == 2, "the pool's two runs never started"
        script.send_signal(signal.SIGTERM)
        script.wait(timeout=120)
        assert script.returncode == 128 + signal.SIGTERM and "Traceback" not in err.read_text(), err.read_text()[-2000:]
        assert len(list((tmp_path / "runs").rglob("metrics.csv"))) == 2, "a run waiting for a worker started"
        for _ in range(100):
            if not any(map(_alive, workers)):
                break
            time.sleep(0.1)
        assert not any(map(_alive, workers)), "a run went on after its script was stopped"
    finally:
        script.kill()
        for pid in filter(_alive, workers):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.slow
def test_fallback_script_reuses_table1s_rf_qd_runs_and_runs_the_literal_fallbacks(per_seed_sweep):
    runs = per_seed_sweep / "runs" / "table1_t"
    logs = sorted((runs / "rf_qd").rglob("metrics.csv"))
    stamps = [p.stat().st_mtime_ns for p in logs]
    proc = _sweep("fallback.py", per_seed_sweep, "--budget", "10", "--seeds", "2", "--jobs", "2", *TINY, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [p.stat().st_mtime_ns for p in logs] == stamps  # Table 1's RF-QD is the refill variant, not run again
    # each variant's seeds in one process (the default), Table 1's rf_qd not at all
    assert "finished rf_qd_literal seeds 0, 1" in proc.stdout and "finished rf_qd_fallback_recovery seeds 0, 1" in proc.stdout
    assert "finished rf_qd seed" not in proc.stdout
    rows = list(csv.DictReader((per_seed_sweep / "results" / "fallback_t.csv").open()))
    assert [(r["fallback"], r["seed"]) for r in rows] == [
        (fb, s) for fb in ("safest", "recovery", "refill_then_safest") for s in ("0", "1")
    ]
    assert all(float(r["exits_after_fallback"]) <= float(r["steps_outside"]) for r in rows)
    # only refill_then_safest refills at a fallback, and each of those refills is a refill
    assert all(float(r["fallback_refills"]) == 0 for r in rows if r["fallback"] != "refill_then_safest")
    assert all(float(r["fallback_refills"]) <= float(r["refills"]) for r in rows)
    assert (per_seed_sweep / "results" / "fallback_t.png").stat().st_size > 10_000
    assert "| recovery |" in (per_seed_sweep / "results" / "fallback_t.md").read_text()


def test_exits_after_a_fallback_are_the_steps_outside_whose_selection_fell_back(monkeypatch, tmp_path):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from common import exits_after_fallback

    # evaluations 2 and 4 fell back (the counter rises there); 2, 3 and 5 ended outside
    (tmp_path / "metrics.csv").write_text(
        "evaluation,fallbacks,end_distance\n1,0,0.5\n2,1,-0.1\n3,1,-0.2\n4,2,0.3\n5,2,0.0\n"
    )
    assert exits_after_fallback(tmp_path, 5) == 1 and exits_after_fallback(tmp_path, 1) == 0


def test_rooms_collisions_split_by_window_and_mode_and_measure_recovery_starts(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    import numpy as np
    from rooms_collisions import mode_counts, recovery_starts, window_rates, windows

    from rfqd_jax.arenas import build_arena
    from rfqd_jax.config import ArenaConfig

    assert windows(50, 1000) == [(1, 50), (51, 288), (289, 525), (526, 762), (763, 1000)]
    modes = ["random", "random", "candidate", "recovery", "candidate", "recovery"]
    rows = [
        {"evaluation": e, "mode": m, "collided": c, "start_x": x, "start_y": 0.0}
        for e, m, c, x in zip(range(1, 7), modes, [True, False, False, True, True, False], [0.0, 0.0, 0.0, 1.7, 0.0, 0.5])
    ]
    assert window_rates(rows, [(1, 2), (3, 6), (7, 8)])[:2] == [50.0, 50.0] and np.isnan(window_rates(rows, [(7, 8)])[0])
    assert mode_counts(rows, 2) == {"candidate": (2, 1), "recovery": (2, 1)}
    start, collided = recovery_starts(rows, build_arena(ArenaConfig(kind="room", room_size=4.0), 0))
    np.testing.assert_allclose(start, [0.3, 1.5], atol=1e-6)  # to the wall at x = 2
    assert collided.tolist() == [True, False]


def test_boundary_time_counts_the_window_after_a_given_evaluation(monkeypatch):
    import numpy as np

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from boundary_time import window_stats

    modes = ["random", "candidate", "recovery", "candidate", "candidate"]
    travel = [(0.0, 0.1), (0.3, 0.4), (5.0, 0.0), (0.0, 0.2), (0.0, 0.6)]  # (dx, dy) of each behaviour
    resets = [False, False, False, True, False]
    rows = [
        {"evaluation": e, "mode": m, "end_distance": d, "fallbacks": f, "steps_outside": o, "x": 1 + dx, "y": dy, "start_x": 1.0, "start_y": 0.0, "reset": z}
        for e, m, d, f, o, (dx, dy), z in zip(range(1, 6), modes, [0.1, -0.2, 1.0, 0.5, 0.9], [0, 1, 1, 3, 3], [0, 1, 1, 1, 1], travel, resets)
    ]
    # 0.5 m counts as near; counters differenced; recovery moves (the 5 m one) not in the travel;
    # toward the boundary: 2 (0.1 -> -0.2) and 4 (1.0 -> 0.5) yes, 5 not counted (4 was reset);
    # fallbacks at 2 (begun 0.1 m inside, ended outside, moved 0.5 m) and 4 (begun 1.0 m inside, 0.2 m)
    fallbacks_after_two = {"near_fallbacks": 0.0, "near_fallbacks_outside": 0.0, "fallback_travel_m": 0.2}
    after_two = {"near_boundary_pct": 100 / 3, "travel_m": 0.4, "toward_boundary_pct": 100.0, "recovery_steps": 1.0, "fallbacks": 2.0, "steps_outside": 0.0}
    assert window_stats(rows, 2, 0.5) == pytest.approx(after_two | fallbacks_after_two)
    fallbacks_every = {"near_fallbacks": 1.0, "near_fallbacks_outside": 1.0, "fallback_travel_m": 0.35}
    every = {"near_boundary_pct": 60.0, "travel_m": 0.35, "toward_boundary_pct": 100.0, "recovery_steps": 1.0, "fallbacks": 3.0, "steps_outside": 1.0}
    assert window_stats(rows, 0, 0.5) == pytest.approx(every | fallbacks_every)
    assert np.isnan(window_stats(rows, 4, 0.5)["fallback_travel_m"])  # no fallback in the window
    rows[4]["fallbacks"] = 4  # 5 falls back where 4 ended, 0.5 m inside, but 4 was reset: not near
    assert window_stats(rows, 0, 0.5)["near_fallbacks"] == 1.0
    rows[4]["reset"], rows[3]["reset"] = False, False  # now 5 counts: 0.5 -> 0.9 is away from it
    assert window_stats(rows, 0, 0.5)["toward_boundary_pct"] == pytest.approx(200 / 3)
    assert window_stats(rows, 0, 0.5)["near_fallbacks"] == 2.0 and window_stats(rows, 0, 0.5)["near_fallbacks_outside"] == 1.0
    with pytest.raises(ValueError, match="after 5"):
        window_stats(rows, 5, 0.5)


def test_fallback_depletion_groups_fallbacks_by_selections_since_the_buffers_refill(monkeypatch):
    import numpy as np

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from fallback_depletion import group_names, group_stats, selections_since_refill

    # 2 and 6 refill; 3, 5, 6 fall back from the buffer, 7 falls back to a recovery move (mode
    # recovery, counter rises) and 4 is a recovery move (takes nothing out of the buffer)
    modes = ["random", "candidate", "candidate", "recovery", "candidate", "candidate", "recovery"]
    travel = [(0.0, 0.0), (0.1, 0.0), (0.3, 0.4), (1.0, 0.0), (0.0, 0.2), (0.6, 0.8), (0.0, 0.3)]
    rows = [
        {"evaluation": e, "mode": m, "refills": r, "fallbacks": f, "end_distance": d, "reset": z, "x": dx, "y": dy, "start_x": 0.0, "start_y": 0.0}
        for e, m, r, f, d, z, (dx, dy) in zip(
            range(1, 8), modes, [0, 1, 1, 1, 1, 2, 2], [0, 0, 1, 1, 2, 3, 4],
            [0.9, 0.3, -0.1, 1.0, 0.4, 0.2, 0.6], [False, False, False, False, True, False, False], travel,
        )
    ]
    assert selections_since_refill(rows).tolist() == [0, 0, 1, 2, 2, 0, 1]
    assert group_names([0, 1, 2]) == ["0", "1", "2+"] and group_names([0, 5, 10]) == ["0-4", "5-9", "10+"]
    # group 0: 2 and 6 (6 fell back, begun where 5 ended 0.4 m inside, but 5 was reset: not near);
    # group 1: 3 (begun 0.3 m inside, ended outside) and 7 (begun 0.2 m inside, ended inside); 2+: 5
    zero, one, two = group_stats(rows, 0, 0.5, [0, 1, 2])
    assert zero == pytest.approx({"selections": 2, "fallbacks": 1, "near_fallbacks": 0, "near_fallbacks_outside": 0, "fallback_travel_m": 1.0})
    assert one == pytest.approx({"selections": 2, "fallbacks": 2, "near_fallbacks": 2, "near_fallbacks_outside": 1, "fallback_travel_m": 0.4})
    assert two == pytest.approx({"selections": 1, "fallbacks": 1, "near_fallbacks": 0, "near_fallbacks_outside": 0, "fallback_travel_m": 0.2})
    after_three = group_stats(rows, 3, 0.5, [0, 1, 2])
    assert [s["selections"] for s in after_three] == [1, 1, 1] and after_three[1]["near_fallbacks_outside"] == 0
    assert np.isnan(group_stats(rows, 6, 0.5, [0, 1, 2])[0]["fallback_travel_m"])  # no fallback there


def test_fallback_depletion_accounts_for_every_selection_and_fallback_of_real_runs(per_seed_sweep, monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from common import fallback_steps, metrics
    from fallback_depletion import buffer_sizes, group_stats

    runs = per_seed_sweep / "runs" / "table1_t"

    def depletion(*edges: str) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "fallback_depletion.py", str(runs), "--budget", "10", "--edges", *edges, "--results", str(per_seed_sweep / "results"), "--tag", "_t"]
        return subprocess.run(cmd, cwd=EXPERIMENTS, capture_output=True, text=True, timeout=300)

    proc = depletion("0", "2")
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = (per_seed_sweep / "results" / "fallback_depletion_t.md").read_text()
    assert all(f"| {v} | 2 | {g} |" in table for v in ("da_qd", "rf_qd", "vanilla_qd") for g in ("0-1", "2+"))
    for log in sorted(runs.rglob("metrics.csv")):
        rows = metrics(log.parent, 10)
        selected = [r["mode"] == "candidate" or fb for r, fb in zip(rows, fallback_steps(rows))]
        for measure in ("since_refill", "buffer"):  # the groups split every selection and every fallback
            stats = group_stats(rows, 0, 0.5, [0, 2], measure)
            assert sum(s["fallbacks"] for s in stats) == rows[-1]["fallbacks"]
            assert sum(s["selections"] for s in stats) == sum(selected)
        sizes = buffer_sizes(rows)
        assert all(size >= 1 for size, chose in zip(sizes, selected) if chose)  # a selection had a candidate to take
    assert depletion("0", "2", "--measure", "buffer").returncode == 0
    assert "| candidates in the buffer |" in (per_seed_sweep / "results" / "fallback_depletion_t.md").read_text()
    bad = depletion("1", "3")
    assert bad.returncode == 2 and "rise strictly from 0" in bad.stderr
    older = [{k: v for k, v in row.items() if k != "candidates"} for row in rows]
    with pytest.raises(ValueError, match="no candidates column"):
        buffer_sizes(older)


def test_falls_are_logged_or_invalid_steps_without_a_collision_or_a_nan_and_the_longest_stretch_is_found(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from falls import definition, fall_stats, fell

    # 2 collided, 3 went NaN (the count rises), 4-5 and 7-9 fell; 8 and 9 ended outside
    valid = [True, False, False, False, False, True, False, False, False, True]
    rows = [
        {"evaluation": e, "valid": v, "collided": e == 2, "discarded_nan": int(e >= 3), "end_distance": -0.4 if e in (8, 9) else 1.0}
        for e, v in zip(range(1, 11), valid)
    ]
    assert fell(rows).tolist() == [False, False, False, True, True, False, True, True, True, False]
    assert fall_stats(rows) == {"falls": 5.0, "collided_falls": 0.0, "longest_stretch": 3.0, "stretch_from": 7.0, "stretch_steps_outside": 2.0}
    assert fall_stats(rows[:3]) == {"falls": 0.0, "collided_falls": 0.0, "longest_stretch": 0.0, "stretch_from": 0.0, "stretch_steps_outside": 0.0}
    logged = [{**row, "fell": e in (2, 4, 9)} for e, row in enumerate(rows, 1)]  # the loop's own column: 2 collided and fell
    assert fell(logged).tolist() == [e in (2, 4, 9) for e in range(1, 11)]
    assert fall_stats(logged)["collided_falls"] == 1.0
    assert "collision or a NaN" in definition(rows) and "with or without a collision" in definition(logged)


def test_tables_read_a_longer_run_at_the_budget(monkeypatch, tmp_path):
    """A run reused from a sweep of a larger budget is read up to the budget, not to its end."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from common import curve, finals, logged

    (tmp_path / "metrics.csv").write_text("evaluation,resets,qd_score\n" + "".join(f"{e},{e * 2},{e / 4}\n" for e in range(1, 13)))
    assert logged(tmp_path) == 12 and logged(tmp_path / "none") == 0
    got = finals([tmp_path, tmp_path], ("qd_score", "resets"), 10)
    assert list(got) == ["qd_score", "resets"] and got["resets"].tolist() == [20.0, 20.0] and got["qd_score"].tolist() == [2.5, 2.5]
    ev, values = curve([tmp_path, tmp_path], "resets", 4)
    assert ev.tolist() == [1, 2, 3, 4] and values.shape == (2, 4)


def test_an_analysis_reads_the_seeds_in_order_and_exits_on_a_run_short_of_the_budget(monkeypatch, tmp_path):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from common import metrics_to_budget, seed_runs

    for seed, rows in [(10, 6), (2, 6), (0, 3)]:
        (tmp_path / f"seed{seed}").mkdir()
        (tmp_path / f"seed{seed}" / "metrics.csv").write_text("evaluation\n" + "".join(f"{e}\n" for e in range(1, rows + 1)))
    assert [d.name for d in seed_runs(tmp_path)] == ["seed0", "seed2", "seed10"]
    assert [r["evaluation"] for r in metrics_to_budget(tmp_path / "seed2", 4)] == [1, 2, 3, 4]
    with pytest.raises(SystemExit, match=r"seed0 has logged 3 of 4 evaluations"):
        metrics_to_budget(tmp_path / "seed0", 4)


def test_emitters_tables_one_prioritisation_from_finished_runs_and_names_the_allowed_ones(tmp_path):
    """``--priorities`` picks the figure's columns; finished runs are read, not run again."""
    emitters = ["iso_line_dd", "cma_max_disagreement", "cma_min_disagreement", "cma_random_direction"]
    for i, emitter in enumerate(emitters):
        run = tmp_path / "runs" / "emitters_t" / f"{emitter}-low_disagreement" / "seed0"
        run.mkdir(parents=True)
        (run / "archive.npz").write_bytes(b"")
        rows = "".join(f"{e},{0.0 if e == 1 else 1.0 + i},{e + i},{i}\n" for e in range(1, 7))
        (run / "metrics.csv").write_text("evaluation,disagreement,num_filled,recovery_steps\n" + rows)
    args = ("--budget", "6", "--seeds", "1")
    proc = _sweep("emitters.py", tmp_path, *args, "--priorities", "low_disagreement", timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "finished" not in proc.stdout
    rows = list(csv.DictReader((tmp_path / "results" / "emitters_t.csv").open()))
    assert [(r["emitter"], r["priority"]) for r in rows] == [(e, "low_disagreement") for e in emitters]
    assert [float(r["num_filled"]) for r in rows] == [6.0, 7.0, 8.0, 9.0]
    assert [float(r["mean_disagreement"]) for r in rows] == [1.0, 2.0, 3.0, 4.0]  # the first step's 0 is no selection
    table = (tmp_path / "results" / "emitters_t.md").read_text().splitlines()
    per_cell = [line.split(" | ")[4] for line in table[2:]]  # recovery steps i over 6 + i cells, per 100 cells
    assert per_cell == ["0.0 ± 0.0", "14.3 ± 0.0", "25.0 ± 0.0", "33.3 ± 0.0"]
    assert (tmp_path / "results" / "emitters_t.png").stat().st_size > 10_000
    wrong = _sweep("emitters.py", tmp_path, *args, "--priorities", "novelty,safety", timeout=300)
    assert wrong.returncode == 2 and "Traceback" not in wrong.stderr
    assert "no such prioritisation safety; allowed: novelty, high_disagreement, low_disagreement" in wrong.stderr


@pytest.mark.slow
def test_imagined_disagreement_runs_every_emitter_from_a_finished_runs_checkpoint(per_seed_sweep, tmp_path):
    run = per_seed_sweep / "runs" / "table1_t" / "rf_qd" / "seed0"
    cmd = [sys.executable, "imagined_disagreement.py", str(run), "--repeats", "2", "--results", str(tmp_path)]
    proc = subprocess.run(cmd, cwd=EXPERIMENTS, capture_output=True, text=True, timeout=600, env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = list(csv.DictReader((tmp_path / "imagined_disagreement.csv").open()))
    assert [r["emitter"] for r in rows[::2]] == ["iso_line_dd", "cma_max_disagreement", "cma_min_disagreement", "cma_random_direction"]
    assert all(int(r["evaluation"]) >= 10 and int(r["new_elites"]) > 0 for r in rows)
    for r in rows:  # a disagreement is an ensemble's spread: positive
        assert float(r["disagreement_new_elites"]) > 0 and float(r["disagreement_first_choice"]) > 0
    stages = [tuple(r[k] for k in ("new_elites", "disagreement_new_elites", "disagreement_buffer")) for r in rows]
    assert stages[0] != stages[1]  # two keys, two imaginations
    assert "| rf_qd/seed0 | cma_min_disagreement |" in (tmp_path / "imagined_disagreement.md").read_text()


def test_imagined_disagreement_names_a_run_it_cannot_read(tmp_path):
    proc = subprocess.run([sys.executable, "imagined_disagreement.py", str(tmp_path / "none"), "--results", str(tmp_path)],
                          cwd=EXPERIMENTS, capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert f"error: {tmp_path / 'none'}: config file" in proc.stderr


def test_border_error_bins_every_executed_candidate_of_real_runs(per_seed_sweep, monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    from border_error import candidate_rows, error, summary
    from common import metrics

    runs = per_seed_sweep / "runs" / "table1_t"
    proc = subprocess.run(
        [sys.executable, "border_error.py", str(runs), "--budget", "10", "--results", str(per_seed_sweep / "results"), "--tag", "_t"],
        cwd=EXPERIMENTS, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = (per_seed_sweep / "results" / "border_error_t.md").read_text()
    pairs = [p for log in sorted((runs / "rf_qd").rglob("metrics.csv")) for p in candidate_rows(metrics(log.parent, 10))]
    assert pairs and f"{len(pairs)} executed candidates" in table  # RF-QD's section
    assert "### vanilla_qd" not in table  # it executes no imagined candidate
    s = summary(pairs)
    assert sum(b["candidates"] for b in s["bins"]) == len(pairs)
    assert sum(b["ended_outside"] for b in s["bins"]) == sum(r["end_distance"] <= 0 for r, _ in pairs)
    assert s["median_error"] == pytest.approx(float(np.median([error(r) for r, _ in pairs])))
