"""The log rows of a step: one ``metrics.csv`` row per run from the host copy of the step's outputs."""

from __future__ import annotations

from typing import Any

import numpy as np

from rfqd_jax.algorithms.counters import as_dict
from rfqd_jax.algorithms.step import MODES, NO_SELECTION
from rfqd_jax.qd.repertoire import AddStatus
from rfqd_jax.torso_path import encode_path


PREDICTED = tuple(
    f"{name}_{column}"
    for name in ("predicted", "predicted_worst", "predicted_settled")
    for column in ("x", "y", "end_distance")
)
"""The executed candidate's predicted end (:func:`~rfqd_jax.algorithms.step.predicted_columns`): empty
in a row that executed no candidate."""


def log_row(out: dict[str, Any], s: int) -> dict[str, Any]:
    """Run ``s``'s row (without ``seed``) of ``out``, the host copy of
    :func:`~rfqd_jax.algorithms.step.seed_record`'s outputs (leading seed axis).

    ``passing_candidates``: how many buffer candidates passed the safety constraint when the
    selection policy chose this evaluation's behaviour, empty (None) when it did not; ``passed``:
    whether the behaviour it chose passed (False: a fallback), empty likewise. :data:`PREDICTED`:
    the executed candidate's predicted end (mean, worst member, the mean from the settled start).
    """
    at = {k: v[s] for k, v in out.items() if k != "counters"}
    counters = as_dict(out["counters"], s)
    row: dict[str, Any] = {"evaluation": counters["evaluations"], "mode": MODES[int(at["mode"])]}
    row["status"] = AddStatus(int(at["status"])).name.lower()
    row.update(dict(zip(("x", "y", "yaw"), at["end_pose"].tolist())))
    row.update(dict(zip(("start_x", "start_y"), at["start_pose"][:2].tolist())))
    row.update(dict(zip(("descriptor_x", "descriptor_y"), at["descriptor"].tolist())))
    row.update(
        fitness=float(at["fitness"]), valid=bool(at["valid"]), collided=bool(at["collided"]), fell=bool(at["fell"]),
        end_distance=float(at["end_distance"]), reset=bool(at["reset"]), disagreement=float(at["disagreement"]),
    )
    row.update({k: float(at[k]) for k in ("coverage", "max_fitness", "num_filled", "qd_score")})
    row["candidates"] = int(at["candidates"])
    passing = int(at["passing"])
    row["passing_candidates"] = passing if passing != NO_SELECTION else None
    row["passed"] = (not bool(at["fallback"])) if passing != NO_SELECTION else None
    executed = bool(np.isfinite(at["predicted_x"]))
    for name in PREDICTED:
        row[name] = float(at[name]) if executed else None
    row.update(counters)
    row["path"] = encode_path(np.asarray(at["path"]))
    return row


def log_rows(out: dict[str, Any], seeds: list[int]) -> list[dict[str, Any]]:
    """The S rows of a step, each ``{"seed": s, **log_row}`` in the order of ``seeds``."""
    return [{"seed": seed, **log_row(out, s)} for s, seed in enumerate(seeds)]
