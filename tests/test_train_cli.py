"""The command line: config errors, a run directory, SIGKILL-and-resume bit for bit."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.test_checkpoint import TINY

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def _train(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rfqd_jax.train", *args], capture_output=True, text=True, timeout=timeout, env=ENV)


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
    proc = _train("--run-dir", str(tmp_path / "run"), override, timeout=120)
    assert proc.returncode == 2
    assert needle in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_missing_config_file_is_a_clean_error(tmp_path):
    proc = _train("--config", str(tmp_path / "nope.yaml"), timeout=120)
    assert proc.returncode == 2 and "cannot be read" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_sigkill_and_resume_ends_bit_for_bit_identical(tmp_path):
    common = TINY + ["loop.budget=30", "loop.checkpoint_every=5", "loop.keep_checkpoints=2"]
    ref = _train("--run-dir", str(tmp_path / "ref"), *common)
    assert ref.returncode == 0, ref.stderr[-2000:]
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "rfqd_jax.train", "--run-dir", str(run_dir), *common], env=ENV,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    ckpt = run_dir / "checkpoints"
    while time.time() < deadline and proc.poll() is None:
        steps = [int(p.name) for p in ckpt.glob("*") if p.name.isdigit()] if ckpt.exists() else []
        if steps and max(steps) >= 15:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    time.sleep(0.3)  # kill mid-step, after the checkpoint
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    resumed = _train("--resume", str(run_dir))
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "resuming" in resumed.stdout
    assert (run_dir / "metrics.csv").read_text() == (tmp_path / "ref" / "metrics.csv").read_text()
    a, b = np.load(run_dir / "archive.npz"), np.load(tmp_path / "ref" / "archive.npz")
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key])
    for name in ("archive.png", "trajectory.png", "curves.png", "config.yaml"):
        assert (run_dir / name).stat().st_size > 0
    again = _train("--run-dir", str(run_dir), *common, timeout=120)
    assert again.returncode == 2 and "already holds a run" in again.stderr


@pytest.mark.slow
def test_quickstart_default_config_runs_end_to_end(tmp_path):
    proc = _train("--run-dir", str(tmp_path / "qs"), timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = (tmp_path / "qs" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 151  # header + the default budget of 150 evaluations
    assert (tmp_path / "qs" / "archive.npz").exists() and (tmp_path / "qs" / "trajectory.png").exists()
