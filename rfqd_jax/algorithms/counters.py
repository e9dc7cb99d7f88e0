"""Per-run counters: the paper's safety metrics and the loop's bookkeeping, as int32 arrays of the run state.

They live in the run state (:class:`~rfqd_jax.algorithms.run_state.RunState`), are updated by
the jitted step and saved with it in checkpoints; the log row of every evaluation carries them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.struct
import jax.numpy as jnp
import numpy as np

from rfqd_jax.types import Array


@flax.struct.dataclass
class Counters:
    """Running totals of one run, each a () int32 array (a leading seed axis in a runner's state).

    Attributes:
        evaluations: behaviours executed in the world (recovery ones included).
        resets: emulated manual resets (those of a fallen robot included).
        steps_outside: evaluations that ended outside the safe region.
        recovery_steps: evaluations chosen by the recovery policy (its escape gaits included).
        collisions: evaluations that touched a wall or a column.
        fallbacks: selections where no candidate passed the safety constraint.
        discarded_nan: evaluations discarded because the simulator went non-finite.
        invalid: evaluations not eligible for the archive (collision, fall or NaN).
        added_new: additions to an empty cell of the real archive.
        added_improved: additions that replaced a worse elite.
        retrains: model trainings.
        refills: candidate-buffer refills by QD in imagination.
        imagined_generations: imagined generations run in total.
        empty_imagination: refills that produced no candidate (a variation offspring ran instead).
        fallback_refills: refills of a buffer that still held candidates, none passing the safety
            constraint (``selection.refill_on_fallback``); counted in ``refills`` too.
        falls: evaluations in which the robot fell (torso too low or turned over).
        falls_in_a_row: the latest evaluations' unbroken run of falls (0 after one that did not
            fall, and after a reset): a robot lying down shows as a growing count.
        fall_resets: resets of a robot that fell ``loop.fall_reset_after`` times in a row.
    """

    evaluations: Array
    resets: Array
    steps_outside: Array
    recovery_steps: Array
    collisions: Array
    fallbacks: Array
    discarded_nan: Array
    invalid: Array
    added_new: Array
    added_improved: Array
    retrains: Array
    refills: Array
    imagined_generations: Array
    empty_imagination: Array
    fallback_refills: Array
    falls: Array
    falls_in_a_row: Array
    fall_resets: Array

    @classmethod
    def zeros(cls) -> Counters:
        """Every counter at 0."""
        return cls(**{f.name: jnp.zeros((), jnp.int32) for f in dataclasses.fields(cls)})

    def add(self, **increments: Array) -> Counters:
        """The counters with ``increments`` (name -> () int or bool array) added."""
        return self.replace(**{k: getattr(self, k) + jnp.asarray(v, jnp.int32) for k, v in increments.items()})


COUNTER_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Counters))
"""The counters' names in log-row order."""


def as_dict(counters: Counters | dict[str, Any], seed: int | None = None) -> dict[str, int]:
    """Plain ints of one run's counters (host copy), for log rows and JSON.

    ``seed``: the index of the run on a leading seed axis (None: the counters have none).
    """
    values = counters if isinstance(counters, dict) else {k: getattr(counters, k) for k in COUNTER_NAMES}
    return {k: int(np.asarray(values[k]) if seed is None else np.asarray(values[k])[seed]) for k in COUNTER_NAMES}
