"""benchmarks/gpu/pack_runs.sh: what a GPU script leaves in $OUT of its runs, also when it is cut short."""

import subprocess
import sys
import tarfile
from pathlib import Path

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
