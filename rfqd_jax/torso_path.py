"""The ``path`` column of ``metrics.csv``: a behaviour's torso positions as one text field.

Each behaviour's :attr:`~rfqd_jax.world.base.BehaviourResult.path` ((P, 2) world x, y in metres)
is written as ``"x0 y0;x1 y1;..."``, each number the shortest text that reads back to the same
float32, so the field is compact, reads back bit for bit, and is the same text for the same
behaviour (a resumed run's ``metrics.csv`` stays byte-identical to an uninterrupted one's).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def encode_path(path: Any) -> str:
    """``path`` (P, 2) as ``"x0 y0;x1 y1;..."`` (float32 values, shortest round-trip text)."""
    points = np.asarray(path, np.float32).reshape(-1, 2)
    return ";".join(f"{str(x)} {str(y)}" for x, y in points)  # str(np.float32): the shortest exact text (format() is not)


def decode_path(text: str) -> np.ndarray:
    """The (P, 2) float32 points of an :func:`encode_path` field.

    Raises:
        ValueError: ``text`` is not ``;``-separated pairs of numbers.
    """
    try:
        points = [[float(v) for v in pair.split()] for pair in text.split(";")]
    except ValueError:
        points = []
    if not points or any(len(p) != 2 for p in points):
        raise ValueError(f"not a torso path ('x0 y0;x1 y1;...'): {text[:40]!r}")
    return np.asarray(points, np.float32)


def row_path(row: dict[str, Any]) -> np.ndarray:
    """The torso path (P, 2) of one metrics row; a row without one (a log from before the column,
    or an empty field) gives the straight segment (2, 2) from its start to its end."""
    text = row.get("path")
    if isinstance(text, str) and text:
        return decode_path(text)
    return np.array([[row["start_x"], row["start_y"]], [row["x"], row["y"]]], np.float32)
