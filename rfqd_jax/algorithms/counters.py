"""Per-run counters, logged after every real evaluation and saved in checkpoints."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass
class Counters:
    """Running totals of one run (the paper's safety metrics and the loop's bookkeeping).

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

    evaluations: int = 0
    resets: int = 0
    steps_outside: int = 0
    recovery_steps: int = 0
    collisions: int = 0
    fallbacks: int = 0
    discarded_nan: int = 0
    invalid: int = 0
    added_new: int = 0
    added_improved: int = 0
    retrains: int = 0
    refills: int = 0
    imagined_generations: int = 0
    empty_imagination: int = 0
    fallback_refills: int = 0
    falls: int = 0
    falls_in_a_row: int = 0
    fall_resets: int = 0

    def as_dict(self) -> dict[str, int]:
        """Plain mapping for logs and JSON."""
        return dataclasses.asdict(self)
