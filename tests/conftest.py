"""Test-session settings and order.

rfqd_jax, imported first, sets the CPU scheduler flag that avoids a known XLA CPU hang with
vmapped MJX (subprocesses inherit it). Every compiled program goes to the persistent cache,
however quick to compile, so the suite's many processes (xdist workers, CLI and experiment
subprocesses) compile each program once. Tests are handed to the workers one by one (modules
that share a module fixture as one group), the slow ones first, so that the workers finish
together. ``-n auto`` starts 3 workers for 2 cores: while one compiles on a single thread or
waits for its subprocesses, the others use the cores.
"""

import importlib
import os

import pytest

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

importlib.import_module("rfqd_jax")  # before any test module imports mujoco: it picks the headless GL backend


WORKER_MEMORY = 3 * 2**30
"""Peak memory of one worker with its subprocesses (4 workers on a 2-core machine: ~12 GiB)."""


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """1.5 workers per core, as many as the memory holds (2 cores: 737 s against 877 s for 2 workers)."""
    cores = os.cpu_count() or 1
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return max(1, min(cores + cores // 2, memory // WORKER_MEMORY))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Slow tests first (a stable sort: otherwise in collection order)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
