"""Meshes and placement: results on 4 (fake CPU) devices equal those on one device.

XLA_FLAGS must be set before JAX starts, so every multi-device check runs in its own
subprocess (``tests/sharding_checks.py``) with ``--xla_force_host_platform_device_count``
and a timeout; what it asserts is in its docstrings. The one-device parts run here.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rfqd_jax.config import ConfigError, ParallelConfig, load_config
from rfqd_jax.sharding import check_divisible, initialize_distributed, make_mesh, mesh_from_config, process_seeds

ROOT = Path(__file__).resolve().parent.parent
SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"


def _env(devices: int, **extra: str) -> dict[str, str]:
    flags = f"--xla_force_host_platform_device_count={devices} {SCHEDULER_FLAG}"
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "XLA_FLAGS": flags, "PYTHONPATH": path, **extra}


def _check(name: str, timeout: float) -> None:
    cmd = [sys.executable, "-m", "tests.sharding_checks", name]
    proc = subprocess.run(cmd, cwd=ROOT, env=_env(4), capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0 and f"ok {name}" in proc.stdout, proc.stderr[-4000:]


def test_one_device_needs_no_mesh():
    assert mesh_from_config(ParallelConfig()) is None
    assert mesh_from_config(ParallelConfig(devices=0)) is None  # this process holds one device
    assert process_seeds([4, 5, 6]) == [4, 5, 6]
    assert initialize_distributed(ParallelConfig()) is False
    with pytest.raises(ConfigError, match="parallel.devices: 2 requested but this process has 1"):
        make_mesh(2)
    check_divisible(3, make_mesh(1), "seeds")


def test_parallel_config_is_validated():
    assert load_config(overrides=["parallel.devices=8"]).parallel.devices == 8
    with pytest.raises(ConfigError, match=r"parallel.devices: -1 is out of range; allowed: \[0, 65536\]"):
        load_config(overrides=["parallel.devices=-1"])
    with pytest.raises(ConfigError, match="parallel.distributed: expected true or false"):
        load_config(overrides=["parallel.distributed=2"])
    from rfqd_jax.algorithms.runner import Runner

    with pytest.raises(ConfigError, match="parallel.distributed: one run does not span hosts"):
        Runner(load_config(overrides=["parallel.distributed=true"]))


def test_imagination_split_over_four_devices_equals_one_device():
    _check("imagination", timeout=300)


def test_batched_vanilla_qd_on_four_devices_equals_one_device_bit_for_bit():
    _check("batched_vanilla", timeout=300)


@pytest.mark.slow
def test_batched_rf_qd_on_four_devices_equals_one_device_without_recompiling():
    _check("batched_rf_qd", timeout=600)


def test_a_single_mjx_run_with_imagination_over_four_devices_compiles_its_step_once():
    _check("single_mjx", timeout=300)


@pytest.mark.slow
def test_batched_mjx_runs_split_over_four_devices():
    _check("batched_mjx", timeout=600)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


@pytest.mark.slow
def test_two_processes_of_a_distributed_job_split_the_seeds(tmp_path: Path):
    """2 local processes of 2 CPU devices each join one job and run 2 seeds each, as one process runs 4."""
    port = _free_port()
    procs = []
    for pid in range(2):
        env = _env(2, JAX_COORDINATOR_ADDRESS=f"localhost:{port}", JAX_NUM_PROCESSES="2", JAX_PROCESS_ID=str(pid))
        cmd = [sys.executable, "-m", "tests.sharding_checks", "distributed", str(tmp_path / f"rows{pid}.json")]
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    try:
        outputs = [p.communicate(timeout=300) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (_, err) in zip(procs, outputs):
        assert p.returncode == 0, err[-4000:]
    from rfqd_jax.algorithms.runner import Runner
    from tests.sharding_checks import SEEDS, _config

    runner = Runner(_config("loop.algorithm=vanilla_qd"), SEEDS)
    expected = [runner.step() for _ in range(10)]
    halves = [json.loads((tmp_path / f"rows{pid}.json").read_text()) for pid in range(2)]
    assert [h0 + h1 for h0, h1 in zip(*halves)] == expected
