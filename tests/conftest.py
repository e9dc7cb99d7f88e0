"""Test-session settings and order.

rfqd_jax, imported first, sets the CPU scheduler flag that avoids a known XLA CPU hang with
vmapped MJX (subprocesses inherit it). Every compiled program goes to the persistent cache,
however quick to compile, so the suite's many processes (xdist workers, CLI and experiment
subprocesses) compile each program once. Tests are handed to the workers one by one (modules
that share a module fixture as one group), the slow ones first, so that the two workers of a
CI machine finish together.
"""

import importlib
import os

import pytest

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

importlib.import_module("rfqd_jax")  # before any test module imports mujoco: it picks the headless GL backend


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Slow tests first (a stable sort: otherwise in collection order)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
