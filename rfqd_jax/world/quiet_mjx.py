"""``mujoco.mjx`` imported without its "Failed to import warp" lines when Warp is not installed.

Importing ``mujoco.mjx`` imports its optional Warp backend, which ``print``\\ s (to stdout, not
through ``logging`` or ``warnings``) ``Failed to import warp: No module named 'warp'`` and the
same for ``mujoco_warp`` when the ``warp`` package is absent. This project never uses that
backend, so those two lines are dropped; any other line printed during the import, including a
Warp that is installed but fails to load, is passed on to stdout unchanged.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import re
import sys
from types import ModuleType

_NOT_INSTALLED = re.compile(r"Failed to import (mujoco_)?warp: No module named '(warp|mujoco_warp)[.'].*")
"""A line of MJX's import saying the optional ``warp`` package is not installed."""


def import_quietly(name: str) -> ModuleType:
    """Import module ``name``, dropping the stdout lines that say Warp is not installed (:data:`_NOT_INSTALLED`)."""
    if name in sys.modules:
        return sys.modules[name]
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured):
            module = importlib.import_module(name)
    finally:
        kept = [line for line in captured.getvalue().splitlines(keepends=True) if not _NOT_INSTALLED.fullmatch(line.rstrip("\n"))]
        sys.stdout.write("".join(kept))
    return module


mjx = import_quietly("mujoco.mjx")
