"""pyproject.toml declares what the README and docs/testing.md promise (read as TOML, no build)."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())

EXACT = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax")
"""The pins that must stay exact: a checkpoint resumes bit for bit only with the versions that wrote it."""


def test_license_python_versions_and_typing_are_declared():
    project = PROJECT["project"]
    assert project["license"] == "MIT" and (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert all(f"Programming Language :: Python :: 3.{minor}" in project["classifiers"] for minor in (11, 12, 13))
    assert project["requires-python"] == ">=3.11"
    assert (ROOT / "rfqd_jax" / "py.typed").is_file()
    assert "py.typed" in PROJECT["tool"]["setuptools"]["package-data"]["rfqd_jax"]


def test_the_jax_and_mujoco_pins_are_exact_and_the_cuda_extra_matches_them():
    pins = {}
    for requirement in PROJECT["project"]["dependencies"]:
        name, spec = re.match(r"([A-Za-z0-9_.-]+)\s*(.*)", requirement).groups()
        pins[name.lower()] = spec
    for name in EXACT:
        assert re.fullmatch(r"==[0-9][0-9.]*", pins[name]), f"{name} is not pinned exactly: {pins[name]!r}"
    (cuda,) = PROJECT["project"]["optional-dependencies"]["cuda"]
    assert cuda == f"jax[cuda12]{pins['jax']}"
