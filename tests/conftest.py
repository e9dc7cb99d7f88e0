"""Test-suite settings and order.

rfqd_jax, imported first, sets the CPU scheduler flag that avoids a known XLA CPU hang with
vmapped MJX (subprocesses inherit it). Every compiled program goes to the persistent cache,
however quick to compile, so the suite's many processes (xdist workers, CLI and experiment
subprocesses) compile each program once. Tests are handed to the workers one by one (the
tests of a module that use its module fixtures as one group, so that the fixture is built once;
the module's other tests go where a worker is free; the tests of any module that start from
:func:`reliability_run` as one group too, so that one worker runs it), the slow ones first, so
that the two workers of a CI machine finish together.
"""

import importlib
import os

import pytest

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

importlib.import_module("rfqd_jax")  # before any test module imports mujoco: it picks the headless GL backend


def _uses_a_module_fixture(item: pytest.Item) -> bool:
    """Whether ``item`` requests (directly or through another fixture) a module-scoped fixture."""
    defs = getattr(item, "_fixtureinfo", None)
    return defs is not None and any(d[-1].scope == "module" for d in defs.name2fixturedefs.values())


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Tests sharing a module fixture, or :func:`reliability_run`, in one xdist group; slow tests first (a stable sort)."""
    for item in items:
        if _uses_a_module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
        if "reliability_run" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("reliability_run"))
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="session")
def reliability_run(tmp_path_factory: pytest.TempPathFactory):
    """The uninterrupted :data:`~tests.helpers.RELIABILITY_RUN` (run once per test process, in
    process): the reference the killed, damaged and starved runs must end identical to. Read only."""
    from rfqd_jax.train import main
    from tests.helpers import RELIABILITY_RUN

    run_dir = tmp_path_factory.mktemp("reliability") / "reference"
    assert main(["--run-dir", str(run_dir), "--no-progress", *RELIABILITY_RUN]) == 0
    return run_dir
