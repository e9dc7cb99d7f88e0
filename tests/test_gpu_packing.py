"""benchmarks/gpu/pack_runs.sh: what a GPU script leaves of its runs in its output directory, also when it is cut short."""

import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bash(script: str, runs: Path, out: Path, snapshot: float = 0.5) -> str:
    """``script`` after sourcing pack_runs.sh; its stdout. ``python3`` is this test's interpreter (rfqd_jax installed)."""
    path = f"{Path(sys.executable).parent}:/usr/bin:/bin"
    env = {"PATH": path, "RUNS_DIR": str(runs), "OUT": str(out), "SNAPSHOT": str(snapshot)}
    proc = subprocess.run(["bash", "-c", f"source benchmarks/gpu/pack_runs.sh\n{script}"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _log(path: Path, rows: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("evaluation,resets\n" + "".join(f"{e},0\n" for e in range(1, rows + 1)))


def _run(run_dir: Path, rows: int, archive: bool = True) -> None:
    """A run's files as the scripts leave them: its log of ``rows`` evaluations, and its archive once it stopped."""
    _log(run_dir / "metrics.csv", rows)
    if archive:
        (run_dir / "archive.npz").write_bytes(b"npz")


def _committed(tmp_path: Path, seeds: list[tuple[int, int, bool]]) -> tuple[Path, Path, Path]:
    """RF-QD runs (seed, rows, archive) made by an earlier run of the script under ``earlier/``, its
    pack moved into ``gpu_runs/`` as a later run finds it committed; returns (earlier, out, gpu_runs)."""
    made, out, carried = tmp_path / "earlier", tmp_path / "out", tmp_path / "gpu_runs"
    for d in (out, carried):
        d.mkdir()
    for seed, rows, archive in seeds:
        _run(made / "rf_qd" / f"seed{seed}", rows, archive)
    _bash("pack_runs", made, out)
    (tarball,) = out.glob("runs_rf_qd.tar.*")
    tarball.rename(carried / tarball.name)
    return made, out, carried


def _members(tarball: Path) -> set[str]:
    with tarfile.open(tarball) as tar:
        return {m.name for m in tar.getmembers() if m.isfile()}


def test_snapshots_follow_the_runs_and_the_last_pack_holds_their_logs_without_checkpoints(tmp_path):
    runs, out = tmp_path / "table1_gpu", tmp_path / "out"
    out.mkdir()
    for seed in (0, 1):
        _log(runs / "rf_qd" / f"seed{seed}" / "metrics.csv", 3)
        (runs / "rf_qd" / f"seed{seed}" / "config.yaml").write_text("seed: 0\n")
        (runs / "rf_qd" / f"seed{seed}" / "checkpoints" / "500").mkdir(parents=True)
        (runs / "rf_qd" / f"seed{seed}" / "checkpoints" / "500" / "state").write_bytes(b"x" * 1000)
    _log(runs / "da_qd" / "seed0" / "metrics.csv", 1)
    # a sweep that goes on while the snapshots run: after the first, seed 0 logs two more evaluations
    grow = f"until [ -s {out}/progress.txt ]; do sleep 0.1; done; printf '4,0\\n5,0\\n' >> {runs}/rf_qd/seed0/metrics.csv; sleep 1.2"
    _bash(f"start_snapshots\n{grow}\nstop_snapshots\npack_runs", runs, out)
    names = sorted(p.name for p in out.iterdir())
    ext = names[-1].rsplit(".", 1)[-1]
    assert names == ["progress.txt", f"runs_da_qd.tar.{ext}", f"runs_rf_qd.tar.{ext}"]  # no half-written .part
    assert _members(out / f"runs_rf_qd.tar.{ext}") == {
        f"rf_qd/seed{s}/{name}" for s in (0, 1) for name in ("metrics.csv", "config.yaml")
    }
    with tarfile.open(out / f"runs_rf_qd.tar.{ext}") as tar:
        log = tar.extractfile("rf_qd/seed0/metrics.csv").read().decode()
    assert log.splitlines()[-1] == "5,0"  # the last pack has the final log
    progress = (out / "progress.txt").read_text().splitlines()
    assert len(progress) >= 2  # the first snapshot (before seed 0 grew) and the last pack
    assert "da_qd/seed0=1 rf_qd/seed0=3 rf_qd/seed1=3" in progress[0]
    assert "da_qd/seed0=1 rf_qd/seed0=5 rf_qd/seed1=3" in progress[-1]


def test_no_runs_yet_packs_nothing(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _bash("start_snapshots\nsleep 1.2\nstop_snapshots\npack_runs", tmp_path / "none", out)
    assert list(out.iterdir()) == []
    (tmp_path / "empty").mkdir()  # the sweep made its directory, no variant's yet
    _bash("pack_runs", tmp_path / "empty", out)
    assert [p.name for p in out.iterdir()] == ["progress.txt"]


def test_runs_brought_back_earlier_are_unpacked_and_only_the_finished_ones_kept(tmp_path):
    """Seeds made by one run of the script, committed as its tarball, are skipped by a later run; a
    run the time limit stopped (an archive, too few rows) or killed (no archive) is dropped to start again."""
    made, out, carried = _committed(tmp_path, [(0, 5, True), (1, 3, True), (2, 5, False)])
    runs = tmp_path / "table1_gpu"
    printed = _bash(f"unpack_runs {carried} 5", runs, out)
    assert sorted(p.name for p in (runs / "rf_qd").iterdir()) == ["seed0"]
    assert (runs / "rf_qd" / "seed0" / "metrics.csv").read_text() == (made / "rf_qd" / "seed0" / "metrics.csv").read_text()
    assert "unfinished, dropped" in printed and f"{runs}/rf_qd/seed1" in printed
    _bash(f"unpack_runs {tmp_path / 'nothing'} 5", tmp_path / "fresh", out)  # nothing carried: nothing made
    assert not (tmp_path / "fresh").exists()


def test_a_run_this_machine_holds_already_is_kept_over_an_older_carried_copy(tmp_path):
    """A later run of the script on the same machine: the committed tarball is older than the machine's
    runs (it was packed from them mid-run), so it must neither shorten nor drop them, nor delete
    the checkpoints they resume from; seeds the machine lacks are still carried in."""
    _, out, carried = _committed(tmp_path, [(0, 5, True), (1, 3, True)])
    runs = tmp_path / "table1_gpu"
    _run(runs / "rf_qd" / "seed1", 5)  # further along here, and finished
    _run(runs / "rf_qd" / "seed2", 4, archive=False)  # under way here, resumable, not in the tarball
    (runs / "rf_qd" / "seed2" / "checkpoints" / "500").mkdir(parents=True)
    printed = _bash(f"unpack_runs {carried} 5", runs, out)
    assert sorted(p.name for p in (runs / "rf_qd").iterdir()) == ["seed0", "seed1", "seed2"]
    assert (runs / "rf_qd" / "seed1" / "metrics.csv").read_text().splitlines()[-1] == "5,0"
    assert (runs / "rf_qd" / "seed2" / "checkpoints" / "500").is_dir()
    assert f"on this machine already, kept: {runs}/rf_qd/seed1" in printed
    assert f"carried, finished: {runs}/rf_qd/seed0" in printed


def test_a_snapshot_taken_while_a_log_grows_is_kept(tmp_path):
    """The runs append to their logs while a snapshot packs them: tar reports the log changed
    (exit 1) and the snapshot must still replace the last one, holding the rows written so far."""
    runs, out = tmp_path / "table1_gpu", tmp_path / "out"
    out.mkdir()
    log = runs / "rf_qd" / "seed0" / "metrics.csv"
    _log(log, 200_000)
    grow = (f"(while [ ! -e {out}/stop ]; do printf '0,0\\n%.0s' {{1..200}} >> {log}; sleep 0.01; done) & writer=$!\n"
            f"until [ \"$(wc -l < {out}/progress.txt 2>/dev/null || echo 0)\" -ge 3 ]; do sleep 0.1; done\n"
            f"ls {out}/runs_rf_qd.tar.* > {out}/kept; touch {out}/stop; wait $writer")
    _bash(f"start_snapshots\n{grow}\nstop_snapshots", runs, out, snapshot=0.2)
    (tarball,) = [Path(p) for p in (out / "kept").read_text().split()]
    with tarfile.open(tarball) as tar:
        rows = tar.extractfile("rf_qd/seed0/metrics.csv").read().decode().splitlines()
    assert rows[0] == "evaluation,resets" and len(rows) > 200_000


def _full_log(path: Path, rows: int) -> list[dict[str, str]]:
    """A metrics log as a run writes it (a column no table reads, floats at full width); its rows."""
    path.parent.mkdir(parents=True, exist_ok=True)
    made = [{"evaluation": str(e), "mode": "candidate", "path": "0.1 0.2;0.3 0.4", "qd_score": repr(e / 3 + 1e-9),
             "resets": str(e // 7), "reset": str(e % 7 == 0)} for e in range(1, rows + 1)]
    path.write_text("evaluation,mode,path,qd_score,resets,reset\n" + "".join(",".join(r.values()) + "\n" for r in made))
    return made


def test_compact_packs_keep_every_nth_row_and_the_last_of_the_columns_read_and_count_as_finished(tmp_path):
    """COMPACT_EVERY=10: the pack holds rows 10, 20, ... and the last (exact counters, the run's end), only
    the columns the scripts read, the archive and config; unpacked, the run is finished at its budget and
    the table scripts read the same final values as from the full log."""
    runs, out, carried = tmp_path / "rooms_gpu", tmp_path / "out", tmp_path / "gpu_runs"
    for d in (out, carried):
        d.mkdir()
    made = _full_log(runs / "rf_qd-0" / "seed0" / "metrics.csv", 25)
    (runs / "rf_qd-0" / "seed0" / "archive.npz").write_bytes(b"npz")
    (runs / "rf_qd-0" / "seed0" / "config.yaml").write_text("seed: 0\n")
    _bash("COMPACT_EVERY=10 pack_runs", runs, out)
    (tarball,) = out.glob("runs_rf_qd-0.tar.*")
    assert _members(tarball) == {f"rf_qd-0/seed0/{n}" for n in ("metrics.csv", "archive.npz", "config.yaml")}
    with tarfile.open(tarball) as tar:
        lines = tar.extractfile("rf_qd-0/seed0/metrics.csv").read().decode().splitlines()
    assert lines[0] == "evaluation,mode,qd_score,resets,reset"  # no path: no table reads it
    assert [line.split(",")[0] for line in lines[1:]] == ["10", "20", "25"]
    assert lines[-1] == f"25,candidate,{float(made[-1]['qd_score']):.7g},3,False"
    tarball.rename(carried / tarball.name)
    again = tmp_path / "later"
    assert "carried, finished" in _bash(f"unpack_runs {carried} 25", again, out)
    sys.path.insert(0, str(ROOT / "experiments"))
    from common import finals

    got = finals([again / "rf_qd-0" / "seed0"], ["qd_score", "resets"], 25)
    np.testing.assert_allclose(got["qd_score"], [25 / 3], rtol=1e-6)
    assert got["resets"].tolist() == [3.0]


def test_a_compact_copy_of_a_log_being_written_leaves_out_its_half_row(tmp_path):
    sys.path.insert(0, str(ROOT / "benchmarks" / "gpu"))
    from compact_runs import compact_log

    text = "evaluation,qd_score\n" + "".join(f"{e},{e}.5\n" for e in range(1, 13)) + "13,1"
    assert compact_log(text, 5, ("qd_score",)).splitlines() == ["evaluation,qd_score", "5,5.5", "10,10.5", "12,12.5"]
    assert compact_log("evaluation,qd_score\n", 5, ("qd_score",)) == "evaluation,qd_score\n"


def test_by_variant_queues_every_seed_of_a_variant_before_the_next_in_run_only_order(tmp_path, monkeypatch):
    """A GPU job resuming runs from checkpoints lists them first in --run-only: they go first, whole."""
    import argparse
    import concurrent.futures as futures
    import contextlib

    monkeypatch.syspath_prepend(str(ROOT / "experiments"))
    import common

    submitted = []

    @contextlib.contextmanager
    def recording_pool(jobs):
        def submit(job, *args):
            submitted.append(Path(args[-1]).relative_to(tmp_path / "table1_t"))
            done = futures.Future()
            done.set_result(None)
            return done

        yield submit

    monkeypatch.setattr(common, "_worker_pool", recording_pool)
    args = argparse.Namespace(run_only=["c", "a"], by_variant=True, seeds=2, runs=tmp_path, tag="_t", overrides=[],
                              budget=10, batched=False, jobs=2, results=tmp_path / "results")
    with pytest.raises(SystemExit):
        common.run_grid(ROOT / "experiments" / "configs" / "table1.yaml", {"a": [], "b": [], "c": []}, args)
    assert submitted == [Path("c", "seed0"), Path("c", "seed1"), Path("a", "seed0"), Path("a", "seed1")]
