"""Importing the package: the CPU scheduler flag it sets for JAX, a user's XLA flags kept."""

import os
import subprocess
import sys

import pytest

SHOW = "import os, rfqd_jax; print(os.environ['XLA_FLAGS'])"


@pytest.mark.parametrize(
    "given,expected",
    [
        (None, "--xla_cpu_enable_concurrency_optimized_scheduler=false"),
        ("--xla_force_host_platform_device_count=2", "--xla_force_host_platform_device_count=2 --xla_cpu_enable_concurrency_optimized_scheduler=false"),
        ("--xla_cpu_enable_concurrency_optimized_scheduler=true", "--xla_cpu_enable_concurrency_optimized_scheduler=true"),
    ],
    ids=["unset", "other flags", "the user's own setting"],
)
def test_import_turns_the_concurrency_optimised_cpu_scheduler_off(given, expected):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"} | ({"XLA_FLAGS": given} if given else {})
    proc = subprocess.run([sys.executable, "-c", SHOW], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == expected
