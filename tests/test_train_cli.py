"""The command line: config errors, a run directory, SIGKILL-and-resume bit for bit, batched seeds, the console."""

import contextlib
import errno
import io
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from rfqd_jax.checkpoint import committed_steps
from rfqd_jax.run_log import read_metrics, read_scalars
from rfqd_jax.train import main
from tests.helpers import SMALL_CIRCLE, TINY

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def _train(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rfqd_jax.train", *args], capture_output=True, text=True, timeout=timeout, env=ENV)


def _train_here(*args: str) -> subprocess.CompletedProcess:
    """``train ARGS`` as :func:`_train` reports it, run in this process: no JAX import, and the
    programs this test process compiled already are not traced again. For the runs a test
    compares with or starts from; the runs killed, signalled or resumed stay subprocesses."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(args))
    return subprocess.CompletedProcess(["train", *args], status, out.getvalue(), err.getvalue())


def _refused(*args: str) -> str:
    """``train.main(args)`` in this process (an argparse exit included) must exit 2 with one line
    on stderr and no traceback, before anything runs; returns that line."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(list(args))
        except SystemExit as stop:
            status = stop.code
    assert status == 2, (status, out.getvalue(), err.getvalue())
    assert "Traceback" not in out.getvalue() + err.getvalue()
    assert len(err.getvalue().strip().splitlines()) == 1, err.getvalue()
    return err.getvalue()


def test_the_command_prints_one_line_and_exits_2_without_a_traceback(tmp_path):
    """The real ``python -m rfqd_jax.train`` (its exit status is main's; nothing else prints):
    a setting only the runner can check, after JAX has started, is one line and exit 2.
    The other refusals below call main in process (a subprocess costs a JAX import each)."""
    proc = _train("--run-dir", str(tmp_path / "run"), "parallel.devices=64", timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "parallel.devices: 64 requested but this process has" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stdout == ""


@pytest.mark.parametrize(
    "override,needle",
    [
        ("loop.algorithm=foo", "loop.algorithm: 'foo' is not allowed; allowed values: rf_qd, da_qd, naive_da_qd, vanilla_qd"),
        ("loop.bogus=1", "loop.bogus: unknown key"),
        ("model.learning_rate=fast", "model.learning_rate: expected a number"),
        ("loop.budget=0", "loop.budget: 0 is out of range; allowed: [1, 10000000]"),
        ("world.gait_s=3.005", "world.gait_s: 3.005 must be a whole multiple of world.ctrl_dt"),
    ],
)
def test_invalid_config_exits_2_with_one_line(override, needle, tmp_path):
    assert needle in _refused("--run-dir", str(tmp_path / "run"), override)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "args,needle",
    [
        (("parallel.devices=64",), "parallel.devices: 64 requested but this process has"),
        (("parallel.distributed=true",), "parallel.distributed: one run does not span hosts"),
        (("--seeds", "0-1", "parallel.distributed=true"), "parallel.distributed: train --seeds writes every seed's files"),
    ],
)
def test_settings_the_runner_checks_exit_2_without_traceback(args, needle, tmp_path):
    assert needle in _refused("--run-dir", str(tmp_path / "run"), *args)
    assert not (tmp_path / "run" / "config.yaml").exists()


def test_missing_config_file_is_a_clean_error(tmp_path):
    assert "cannot be read" in _refused("--config", str(tmp_path / "nope.yaml"))


def _logged_rows(run_dir) -> int:
    path = run_dir / "metrics.csv"
    return max(len(path.read_text().splitlines()) - 1, 0) if path.exists() else 0


def _kill_when(args: list[str], ready) -> None:
    """Start ``train ARGS``, SIGKILL it mid-step once ``ready()`` holds (it must not finish first)."""
    proc = subprocess.Popen([sys.executable, "-m", "rfqd_jax.train", *args], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and not ready():
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


@pytest.mark.slow
def test_quickstart_default_config_runs_end_to_end(tmp_path):
    proc = _train("--run-dir", str(tmp_path / "qs"), timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = (tmp_path / "qs" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 151  # header + the default budget of 150 evaluations
    assert (tmp_path / "qs" / "archive.npz").exists() and (tmp_path / "qs" / "trajectory.png").exists()


def _same_archives(a_dir, b_dir) -> None:
    a, b = np.load(a_dir / "archive.npz"), np.load(b_dir / "archive.npz")
    assert a.files == b.files
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("seeds", [None, [0, 1]], ids=["sequential", "batched"])
def test_a_run_puts_the_callers_signal_handlers_back(tmp_path, seeds):
    """Inside ``run`` SIGINT/SIGTERM only ask it to stop; once it returns the caller's handlers are
    back (a pool worker's next job, or Ctrl-C in an interactive interpreter, would otherwise find them swallowed)."""
    from rfqd_jax.config import load_config
    from rfqd_jax.train import run

    def callers(signum, frame):
        raise AssertionError("no signal was sent")

    before = {sig: signal.signal(sig, callers) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        config = load_config(overrides=TINY + ["loop.algorithm=vanilla_qd", "loop.budget=3", f"loop.run_dir={tmp_path}"])
        if seeds is None:
            run(config, progress=False)
        else:
            run(config, seeds, progress=False)
        assert signal.getsignal(signal.SIGINT) is callers and signal.getsignal(signal.SIGTERM) is callers
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def test_batched_seeds_write_what_sequential_runs_write(tmp_path):
    """``--seeds 0-1``: seed 1's directory holds the files of a sequential ``seed=1`` run, its log bit for bit."""
    common = TINY + ["loop.algorithm=vanilla_qd", "loop.budget=14", "arena.radius=0.4", "loop.random_init=4"]
    batched = _train("--run-dir", str(tmp_path / "batch"), "--seeds", "0-1", *common)
    assert batched.returncode == 0, batched.stderr[-2000:]
    sequential = _train_here("--run-dir", str(tmp_path / "seq1"), "seed=1", *common)
    assert sequential.returncode == 0, sequential.stderr[-2000:]
    batch, seq = tmp_path / "batch", tmp_path / "seq1"
    assert yaml.safe_load((batch / "seeds.yaml").read_text()) == {"seeds": [0, 1]}
    for seed in (0, 1):
        for name in ("metrics.csv", "archive.npz", "archive.png", "trajectory.png", "curves.png", "config.yaml"):
            assert (batch / f"seed{seed}" / name).stat().st_size > 0
        assert any((batch / f"seed{seed}" / "tensorboard").iterdir())
    assert (batch / "seed1" / "metrics.csv").read_text() == (seq / "metrics.csv").read_text()
    assert (batch / "seed0" / "metrics.csv").read_text() != (seq / "metrics.csv").read_text()
    _same_archives(batch / "seed1", seq)
    seed_config, seq_config = (yaml.safe_load((d / "config.yaml").read_text()) for d in (batch / "seed1", seq))
    assert seed_config["loop"].pop("run_dir") == str(batch / "seed1")
    seq_config["loop"].pop("run_dir")
    assert seed_config == seq_config
    assert "already holds a run" in _refused("--run-dir", str(batch), "--seeds", "0-1", *common)


@pytest.mark.slow
def test_batched_resume_continues_bit_for_bit(tmp_path):
    """A batched RF-QD run cut at evaluation 13 and resumed ends as the uninterrupted one."""
    common = ["--seeds", "0,2", *TINY, "arena.radius=0.4", "loop.budget=20", "loop.checkpoint_every=5", "loop.keep_checkpoints=10"]
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    proc = _train_here("--run-dir", str(ref), *common)
    assert proc.returncode == 0, proc.stderr[-2000:]
    shutil.copytree(ref, cut)  # a second run would be the same run (runs are reproducible): a copy stands for it
    # what a kill during evaluation 14 leaves: checkpoints up to 10, rows up to 13, no results
    for step in (15, 20):
        shutil.rmtree(cut / "checkpoints" / str(step))
    for seed in (0, 2):
        log = cut / f"seed{seed}" / "metrics.csv"
        log.write_text("".join(log.read_text().splitlines(keepends=True)[:14]))
        for name in ("archive.npz", "archive.png", "trajectory.png", "curves.png"):
            (cut / f"seed{seed}" / name).unlink()
    resumed = _train_here("--resume", str(cut))  # nothing was killed: resumed in this process (killed runs resume in new ones)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "resuming" in resumed.stdout and "at evaluation 10 (2 seeds)" in resumed.stdout
    for seed in (0, 2):
        expected = (ref / f"seed{seed}" / "metrics.csv").read_text()
        assert (cut / f"seed{seed}" / "metrics.csv").read_text() == expected
        assert len(expected.splitlines()) == 21
        _same_archives(cut / f"seed{seed}", ref / f"seed{seed}")
    after = "".join("".join((ref / f"seed{seed}" / "metrics.csv").read_text().splitlines(keepends=True)[11:]) for seed in (0, 2))
    assert ",candidate," in after and ",recovery," in after  # the resumed stretch held selections and recoveries


def test_batched_damaged_checkpoint_is_refused(tmp_path):
    run_dir = tmp_path / "run"
    proc = _train_here("--run-dir", str(run_dir), "--seeds", "0-1", *TINY, "loop.algorithm=vanilla_qd", "loop.budget=3")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(committed_steps(run_dir)) == [0, 3]
    logs = {seed: (run_dir / f"seed{seed}" / "metrics.csv").read_bytes() for seed in (0, 1)}
    for step in (0, 3):
        state = run_dir / "checkpoints" / str(step) / "state"
        victim = max((p for p in state.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
        data = bytearray(victim.read_bytes())
        data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)
        victim.write_bytes(bytes(data))
    resumed = _train("--resume", str(run_dir), "loop.budget=5", timeout=300)  # extended: a finished run is not restored
    assert resumed.returncode == 2
    assert "error: no intact checkpoint to resume from (damaged: [3, 0])" in resumed.stderr
    assert "checkpoint 3 is damaged (file digest mismatch)" in resumed.stdout
    assert "Traceback" not in resumed.stderr
    advice = f"to start the run over from its config.yaml, move {run_dir / 'checkpoints'} aside and --resume {run_dir} again"
    assert advice in resumed.stderr
    (run_dir / "checkpoints").rename(run_dir / "checkpoints.damaged")  # as the line says
    again = _train_here("--resume", str(run_dir))
    assert again.returncode == 0, again.stderr[-2000:]
    assert "holds no checkpoint yet" in again.stdout
    for seed in (0, 1):  # both seeds run again from evaluation 0, as before
        assert (run_dir / f"seed{seed}" / "metrics.csv").read_bytes() == logs[seed]


@pytest.mark.parametrize(
    "spec,needle",
    [
        ("0,x", "--seeds: 'x' is not a seed or a FIRST-LAST range"),
        ("0-3,2", "--seeds: seed 2 is given twice"),
        ("4-1", "--seeds: '4-1' is out of range"),
        ("2147483648", "--seeds: '2147483648' is out of range"),
        ("", "--seeds: '' is not a seed"),
        ("0-2147483647", "--seeds: more than 1024 seeds in one batch"),
    ],
)
def test_invalid_seeds_exit_2_with_one_line(spec, needle, tmp_path):
    assert needle in _refused("--run-dir", str(tmp_path / "run"), "--seeds", spec)
    assert not (tmp_path / "run").exists()


def test_seeds_contradicting_the_run_to_resume_are_refused(tmp_path):
    single, batched = tmp_path / "single", tmp_path / "batched"
    single.mkdir()
    batched.mkdir()
    (batched / "seeds.yaml").write_text("seeds: [0, 1]\n")
    assert "does not hold batched replications" in _refused("--resume", str(single), "--seeds", "0-1")
    assert "holds seeds [0, 1]; resume it without --seeds" in _refused("--resume", str(batched), "--seeds", "0-2")


# --------------------------------------------------------------------------- console, in process

RUN = [*TINY, *SMALL_CIRCLE, "loop.budget=14", "--no-progress"]
"""An RF-QD run with retrainings at evaluations 8 and 14 (``loop.random_init=8``, ``loop.retrain_every=6``)."""


def _main(*args: str) -> tuple[int, str, str]:
    """``train.main(args)`` in this process: its exit status, stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(args))
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A sequential and a batched (seeds 0, 1) run of :data:`RUN`: (run directory, status, stdout, stderr) each."""
    root = tmp_path_factory.mktemp("console")
    return {
        "sequential": (root / "seq", *_main("--run-dir", str(root / "seq"), *RUN, "loop.log_every=4")),
        "batched": (root / "bat", *_main("--run-dir", str(root / "bat"), "--seeds", "0-1", *RUN, "loop.log_every=7")),
    }


LINE = re.compile(
    r"evaluation (\d+)/14  QD-score (\S+)  coverage (\S+)%  resets (\d+)  steps outside (\d+)  (\S+) eval/s  ETA (\d+:\d\d:\d\d)(.*)"
)


def _expected(rows: list[dict]) -> tuple[str, str, int, int, int]:
    """QD-score and coverage (mean over seeds) as printed, resets, steps outside, recovery steps (summed)."""
    qd = f"{np.mean([r['qd_score'] for r in rows]):.1f}"
    cov = f"{100 * np.mean([r['coverage'] for r in rows]):.1f}"
    return qd, cov, *(sum(r[k] for r in rows) for k in ("resets", "steps_outside", "recovery_steps"))


@pytest.mark.parametrize("kind,every,seeds", [("sequential", 4, None), ("batched", 7, [0, 1])])
def test_a_run_without_a_bar_logs_every_n_evaluations_and_ends_with_a_summary(finished, kind, every, seeds):
    run_dir, status, out, err = finished[kind]
    assert status == 0, err[-2000:]
    logs = [read_metrics(run_dir)] if seeds is None else [read_metrics(run_dir / f"seed{s}") for s in seeds]
    lines = [m for m in map(LINE.fullmatch, err.splitlines()) if m]
    assert [int(m[1]) for m in lines] == sorted({*range(every, 15, every), 14})
    for m in lines:
        evaluation = int(m[1])
        qd, cov, resets, outside, _ = _expected([log[evaluation - 1] for log in logs])
        assert (m[2], m[3], int(m[4]), int(m[5])) == (qd, cov, resets, outside)
        assert float(m[6]) > 0
        assert m[8] == ("" if seeds is None else "  (2 seeds: mean QD-score and coverage, summed counts)")
    assert lines[-1][7] == "0:00:00"
    qd, cov, resets, outside, recovery = _expected([log[-1] for log in logs])
    summary = out.splitlines()
    assert re.fullmatch(r"budget reached: 14/14 evaluations, \d+:\d\d:\d\d in this run", summary[0])
    of = "" if seeds is None else " (mean of 2 seeds; counts summed)"
    assert summary[1] == f"QD-score {qd}  coverage {cov}%  resets {resets}  steps outside {outside}  recovery steps {recovery}{of}"
    assert summary[2].startswith(f"files: {run_dir}/" + ("" if seeds is None else "seed<s>/ for seeds 0,1"))
    assert summary[3] == f"run directory: {run_dir}"
    assert recovery > 0 and outside > 0  # the small circle made the summary's counts non-trivial


@pytest.mark.parametrize("kind", ["sequential", "batched"])
def test_tensorboard_gets_the_model_losses_and_the_imagination(finished, kind):
    run_dir = finished[kind][0]
    selected = 0
    for d in [run_dir] if kind == "sequential" else [run_dir / "seed0", run_dir / "seed1"]:
        scalars, rows = read_scalars(d / "tensorboard"), read_metrics(d)
        for tag in ("holdout_mse", "initial_holdout_mse", "holdout_nll", "train_nll", "epochs", "train_transitions"):
            assert [step for step, _ in scalars[f"model/{tag}"]] == [8, 14], tag  # once per retraining
        for (_, best), (_, initial) in zip(scalars["model/holdout_mse"], scalars["model/initial_holdout_mse"]):
            assert 0 < best <= initial  # early stopping keeps the best weights, epoch 0's included
        assert all(1 <= epochs <= 4 for _, epochs in scalars["model/epochs"])  # model.max_epochs=4
        transitions = [n for _, n in scalars["model/train_transitions"]]
        assert transitions[0] < transitions[1]  # the second training saw six more behaviours
        for column in ("refills", "imagined_generations", "candidates", "qd_score"):
            tag = column if column == "qd_score" else f"imagination/{column}"
            assert scalars[tag] == [(r["evaluation"], pytest.approx(float(r[column]))) for r in rows], column
        passing = [(r["evaluation"], float(r["passing_candidates"])) for r in rows if r["passing_candidates"] != ""]
        assert scalars.get("imagination/passing_candidates", []) == passing  # where the policy chose
        selected += len(passing)
    assert selected > 0


@pytest.mark.parametrize("kind,seeds", [("sequential", ()), ("batched", ("--seeds", "0-1"))])
def test_resuming_a_finished_run_says_so_and_builds_nothing(finished, kind, seeds, monkeypatch):
    run_dir = finished[kind][0]
    _no_runner(monkeypatch)
    plots = {p: p.stat().st_mtime_ns for p in run_dir.rglob("*.png")}
    status, out, err = _main("--resume", str(run_dir))
    assert (status, err) == (0, "")
    assert out == (
        f"{run_dir} is finished: budget reached (14/14 evaluations); extend it with --resume {run_dir} loop.budget=N (N > 14)\n"
    )
    assert {p: p.stat().st_mtime_ns for p in run_dir.rglob("*.png")} == plots
    # a new run into it is refused before a runner is built
    status, out, err = _main("--run-dir", str(run_dir), *seeds, *RUN)
    assert status == 2 and err == f"error: {run_dir} already holds a run: continue it with --resume {run_dir} or pick another --run-dir\n"


def _no_runner(monkeypatch) -> None:
    """Building a runner fails the test."""
    from rfqd_jax.algorithms.runner import Runner

    def refuse(*args, **kwargs):
        raise AssertionError("a runner was built")

    monkeypatch.setattr(Runner, "__init__", refuse)


def test_a_finished_run_extends_with_a_larger_budget(finished, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(finished["sequential"][0], run_dir)
    status, out, err = _main("--resume", str(run_dir), "loop.budget=16")
    assert status == 0, err[-2000:]
    assert f"resuming {run_dir} at evaluation 14" in out and "budget reached: 16/16 evaluations" in out
    assert [r["evaluation"] for r in read_metrics(run_dir)] == list(range(1, 17))
    assert committed_steps(run_dir)[-1] == 16


def test_a_seed_directory_with_a_log_is_refused_before_a_runner_is_built(tmp_path, monkeypatch):
    _no_runner(monkeypatch)
    (tmp_path / "seed1").mkdir()
    (tmp_path / "seed1" / "metrics.csv").write_text("evaluation\n")
    status, _, err = _main("--run-dir", str(tmp_path), "--seeds", "0-1", *RUN)
    assert status == 2 and "already holds a run" in err and not (tmp_path / "checkpoints").exists()


def test_ctrl_c_while_the_run_is_set_up_exits_130(tmp_path, monkeypatch):
    from rfqd_jax.algorithms.runner import Runner

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(Runner, "__init__", interrupted)
    status, _, err = _main("--run-dir", str(tmp_path / "run"), *RUN)
    assert status == 130 and err == "interrupted before the run started: nothing to checkpoint\n"


def test_print_config_prints_the_resolved_yaml_and_exits(tmp_path):
    from rfqd_jax.config import config_to_dict, load_config
    from rfqd_jax.train import default_config_path

    config = tmp_path / "c.yaml"
    config.write_text("loop:\n  budget: 300\nmodel:\n  ensemble_size: 3\n")
    status, out, err = _main("--config", str(config), "--print-config", "--run-dir", str(tmp_path / "run"), "loop.budget=1e3")
    assert (status, err) == (0, "")
    printed = yaml.safe_load(out)
    assert printed["loop"]["budget"] == 1000 and printed["model"]["ensemble_size"] == 3  # override over file
    assert printed["model"]["hidden_sizes"] == [500, 500] and printed["loop"]["run_dir"] == str(tmp_path / "run")  # defaults
    assert printed == config_to_dict(load_config(config, ["loop.budget=1000", f"loop.run_dir={tmp_path / 'run'}"]))
    assert not (tmp_path / "run").exists()
    status, out, _ = _main("--print-config")
    assert status == 0 and yaml.safe_load(out) == config_to_dict(load_config(default_config_path()))


def test_help_lists_every_config_section_and_key(capsys):
    import dataclasses

    from rfqd_jax.config import Config

    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    flat = " ".join(out.split())
    assert "--print-config" in out and "130 stopped by SIGINT (Ctrl-C), 143 stopped by SIGTERM" in flat
    for section in dataclasses.fields(Config):
        value = getattr(Config(), section.name)
        if dataclasses.is_dataclass(value):
            assert f"\n  {section.name}: " in out
            assert all(f"{key.name}=" in flat for key in dataclasses.fields(value))


def test_an_unknown_key_is_one_line_naming_the_closest(tmp_path):
    status, out, err = _main("--run-dir", str(tmp_path / "run"), "loop.budjet=3")
    assert status == 2 and err.startswith("config error: loop.budjet: unknown key (did you mean loop.budget?)")
    assert len(err.splitlines()) == 1 and not (tmp_path / "run").exists()


def _rows_reach(run_dir, count: int):
    return lambda: _logged_rows(run_dir) >= count


def _signal_when(args: list[str], ready, sig: signal.Signals) -> subprocess.CompletedProcess:
    """Start ``train ARGS``, send ``sig`` once ``ready()`` holds; the finished process with its output."""
    proc = subprocess.Popen([sys.executable, "-m", "rfqd_jax.train", *args], env=ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and not ready():
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before the signal"
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=600)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def test_sigint_exits_130_and_sigterm_143_after_checkpointing(tmp_path):
    """Ctrl-C mid-run checkpoints, writes the results and exits 130 (so ``train && evaluate`` stops);
    SIGTERM does the same with 143; the run resumes from where each stopped."""
    run_dir = tmp_path / "run"
    common = [*TINY, "loop.algorithm=vanilla_qd", "loop.budget=5000", "loop.checkpoint_every=1000"]
    stopped = _signal_when(["--run-dir", str(run_dir), *common], _rows_reach(run_dir, 3), signal.SIGINT)
    assert stopped.returncode == 130, stopped.stderr[-2000:]
    at = _logged_rows(run_dir)
    assert f"stopped by SIGINT at evaluation {at}/5000" in stopped.stdout and "Traceback" not in stopped.stderr
    assert committed_steps(run_dir) == [0, at] and (run_dir / "archive.npz").exists()
    again = _signal_when(["--resume", str(run_dir)], _rows_reach(run_dir, at + 2), signal.SIGTERM)
    assert again.returncode == 143, again.stderr[-2000:]
    assert f"resuming {run_dir} at evaluation {at}" in again.stdout
    assert f"stopped by SIGTERM at evaluation {_logged_rows(run_dir)}/5000" in again.stdout
    assert committed_steps(run_dir)[-1] == _logged_rows(run_dir) > at


def _kill_at(moment: str, *args: str) -> None:
    """``train ARGS`` killed by SIGKILL at ``moment`` (:mod:`tests.kill_points`)."""
    proc = subprocess.run([sys.executable, "-m", "tests.kill_points", moment, *args], capture_output=True, text=True,
                          timeout=600, env=ENV, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == -signal.SIGKILL, (moment, proc.returncode, proc.stderr[-2000:])


@pytest.mark.slow
def test_a_run_killed_at_any_moment_resumes_to_the_uninterrupted_runs_bytes(reliability_run, tmp_path):
    """SIGKILLs at moments drawn from a fixed seed: before checkpoint 0 (only the settings written),
    between checkpoint 0's commit and its digests, the same at a periodic checkpoint, after a
    row past the newest checkpoint, and once from outside mid-evaluation; resumed after each,
    the run ends with the uninterrupted run's metrics.csv and archive.npz, byte for byte, and
    its plots and config. (The kills from outside before the first periodic checkpoint and
    after one, of the test this one grew from, are the moments drawn here.)"""
    import random

    from tests.helpers import RELIABILITY_RUN

    rng = random.Random(49)
    periodic = 5 * rng.randint(1, 3)
    row = rng.choice([e for e in range(periodic + 1, periodic + 10) if e % 5])
    outside = rng.randint(row + 3, 34)
    run_dir = tmp_path / "killed"
    _kill_at("before-checkpoint:0", "--run-dir", str(run_dir), *RELIABILITY_RUN)
    assert (run_dir / "config.yaml").exists() and committed_steps(run_dir) == []
    _kill_at("before-digests:0", "--resume", str(run_dir))
    assert committed_steps(run_dir) == [0] and not (run_dir / "checkpoints" / "0" / "state_files.sha256.json").exists()
    _kill_at(f"before-digests:{periodic}", "--resume", str(run_dir))
    assert max(committed_steps(run_dir)) == periodic
    _kill_at(f"after-row:{row}", "--resume", str(run_dir))
    assert _logged_rows(run_dir) == row
    _kill_when(["--resume", str(run_dir)], lambda: _logged_rows(run_dir) >= outside)
    resumed = _train("--resume", str(run_dir))
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"resuming {run_dir} at evaluation" in resumed.stdout
    assert (run_dir / "metrics.csv").read_bytes() == (reliability_run / "metrics.csv").read_bytes()
    for name in ("archive.png", "trajectory.png", "curves.png", "config.yaml"):
        assert (run_dir / name).stat().st_size > 0
    _same_archives(run_dir, reliability_run)
    assert (run_dir / "archive.npz").read_bytes() == (reliability_run / "archive.npz").read_bytes()


def _bad_config_file(tmp_path) -> list[str]:
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff")
    return ["--config", str(path)]


def _invalid_yaml(tmp_path) -> list[str]:
    path = tmp_path / "bad.yaml"
    path.write_text("loop:\n  budget: 10\n  log_every: [1, 2\n")
    return ["--config", str(path)]


def _a_file_as_run_dir(tmp_path) -> list[str]:
    (tmp_path / "taken").write_text("not a directory\n")
    return ["--run-dir", str(tmp_path / "taken")]


def _run_dir_with(text: bytes | None):
    def make(tmp_path) -> list[str]:
        run_dir = tmp_path / "run"
        (run_dir / "checkpoints" / "0").mkdir(parents=True)
        if text is not None:
            (run_dir / "config.yaml").write_bytes(text)
        return ["--resume", str(run_dir)]
    return make


@pytest.mark.parametrize(
    "make_args,needles",
    [
        (_bad_config_file, ["binary.yaml: not UTF-8 text (byte 0 is 0x89)"]),
        (_invalid_yaml, ["bad.yaml:4:1: not valid YAML (expected ',' or ']', but got '<stream end>')"]),
        (lambda p: ["model.hidden_sizes=[-4,16]"], ["model.hidden_sizes[0]: -4 is out of range; allowed: [1, 65536]"]),
        (lambda p: ["model.hidden_sizes=[]"], ["model.hidden_sizes: empty; allowed: a list of one or more"]),
        (lambda p: ["repertoire.resolution=[0,0]"], ["repertoire.resolution[0]: 0 is out of range; allowed: [1, 100000]"]),
        (_a_file_as_run_dir, ["loop.run_dir:", "taken is a file, not a directory"]),
        (lambda p: ["arena.kind=room", "arena.columns=[[100,100]]"],
         ["arena.columns[0]: (100.0, 100.0) is outside the room; allowed: x and y in [-2.0, 2.0]"]),
        (lambda p: ["arena.beta=5"], ["arena.beta: 5.0 must be below the largest distance"]),
        (_run_dir_with(b""), ["config.yaml is empty: the run's settings are lost"]),
        (_run_dir_with(b"\n  \n"), ["config.yaml is empty"]),
        (_run_dir_with(b"seed: 0\nloop: {budget: 4\n"), ["config.yaml is damaged (not valid YAML)"]),
        (_run_dir_with(b"\xff\xfe\x00"), ["config.yaml is damaged (not UTF-8 text)"]),
        (_run_dir_with(b"- 1\n"), ["config.yaml is damaged (not a mapping of sections)"]),
        (_run_dir_with(None), ["holds no config.yaml", "start it with --run-dir"]),
        (lambda p: ["--resume", str(p / "nowhere")], ["nowhere: no such run directory"]),
    ],
    ids=["binary-config", "invalid-yaml", "negative-layer", "no-layers", "zero-resolution", "run-dir-is-a-file",
         "column-outside-room", "beta-too-large", "empty-run-config", "blank-run-config", "damaged-run-config",
         "binary-run-config", "list-run-config", "no-run-config", "no-run-dir"],
)
def test_bad_input_is_one_line_and_exit_2(make_args, needles, tmp_path, capsys):
    """Every bad input found by trying to break the CLI: one line on stderr naming the problem,
    exit status 2, no traceback, nothing run (in process: fast)."""
    from rfqd_jax.train import main

    args = make_args(tmp_path)
    if "--run-dir" not in args and "--resume" not in args:
        args = ["--run-dir", str(tmp_path / "run"), *args]
    try:
        code = main(args)
    except SystemExit as stop:
        code = stop.code
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert len(err.strip().splitlines()) == 1, err
    for needle in needles:
        assert needle in err
    assert "Traceback" not in out + err
    assert not (tmp_path / "run" / "metrics.csv").exists()


FULL_DISK = (
    'RESOURCE_EXHAUSTED: Error writing "world.mujoco_state/0" in OCDBT database at local file "{d}/": Failed writing: '
    '"{d}/d/d610ed58": Failed to write 596 bytes to file 18: No space left on device [os_error_code=\'28\']'
)
"""What orbax's array writer raised on a full disk (a 2 MB tmpfs, orbax 0.11, tensorstore; 2026-12-22)."""


def _fail_checkpoint_35(monkeypatch, run_dir):
    import orbax.checkpoint as ocp

    save = ocp.CheckpointManager.save

    def saving(self, step, *args, **kwargs):
        if step == 35:
            raise ValueError(FULL_DISK.format(d=run_dir / "checkpoints" / "35.orbax-checkpoint-tmp"))
        return save(self, step, *args, **kwargs)

    monkeypatch.setattr(ocp.CheckpointManager, "save", saving)


def _fail_digests_35(monkeypatch, run_dir):
    from rfqd_jax import checkpoint

    write = checkpoint.write_atomic

    def writing(path, data):
        if path.parent.name == "35":
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        write(path, data)

    monkeypatch.setattr(checkpoint, "write_atomic", writing)


def _fail_row_33(monkeypatch, run_dir):
    import csv

    writerow = csv.DictWriter.writerow

    def writing(self, row):
        if row.get("evaluation") == 33:
            raise OSError(errno.ENOSPC, "No space left on device")
        return writerow(self, row)

    monkeypatch.setattr(csv.DictWriter, "writerow", writing)


def _read_only_checkpoints(monkeypatch, run_dir):
    (run_dir / "checkpoints").chmod(0o555)  # the test gives the mode back


@pytest.mark.parametrize(
    "fail,needle,kept",
    [
        (_fail_checkpoint_35, "no space left on device writing {d}/checkpoints/35.orbax-checkpoint-tmp/d/", 30),
        (_fail_digests_35, "permission denied writing {d}/checkpoints/35/state_files.sha256.json", 35),
        (_fail_row_33, "no space left on device writing {d}/metrics.csv", 30),
        pytest.param(_read_only_checkpoints, "permission denied writing {d}/checkpoints/35", 30, marks=pytest.mark.skipif(
            os.geteuid() == 0, reason="root writes into a read-only directory: the monkeypatched cases stand for it")),
    ],
    ids=["checkpoint-disk-full", "digests-permission-denied", "metrics-disk-full", "read-only-checkpoints"],
)
def test_a_failed_write_ends_in_one_line_and_the_run_resumes_to_the_same_bytes(
    fail, needle, kept, reliability_run, tmp_path, capsys, monkeypatch
):
    """A full disk or a permission denied, on a checkpoint, its digests or a metrics row: one line
    saying what failed, that nothing committed is lost and how to go on, exit 74; resumed once
    the disk has room, the run ends as the uninterrupted one."""
    from rfqd_jax.train import EXIT_WRITE_ERROR, main

    run_dir = tmp_path / "run"
    shutil.copytree(reliability_run, run_dir)
    for step in (35, 40):  # what a run stopped during evaluation 31 leaves
        shutil.rmtree(run_dir / "checkpoints" / str(step))
    log = run_dir / "metrics.csv"
    log.write_bytes(b"".join(log.read_bytes().splitlines(keepends=True)[:31]))
    (run_dir / "archive.npz").unlink()
    fail(monkeypatch, run_dir)
    try:
        assert main(["--resume", str(run_dir)]) == EXIT_WRITE_ERROR
    finally:
        (run_dir / "checkpoints").chmod(0o755)
        monkeypatch.undo()
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert needle.format(d=run_dir.absolute() if "checkpoints" in needle else run_dir) in err
    assert f"nothing committed is lost (checkpoint {kept} and those before it are intact)" in err
    assert err.strip().endswith(f"continue with --resume {run_dir}")
    assert main(["--resume", str(run_dir)]) == 0
    assert log.read_bytes() == (reliability_run / "metrics.csv").read_bytes()
    _same_archives(run_dir, reliability_run)
