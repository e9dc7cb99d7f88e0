"""The algorithms of the paper as named things: what each one uses, how it chooses, when it is reset.

Four algorithms run in the same reset-free loop (:mod:`rfqd_jax.algorithms.runner`); they
differ only in the answers to four questions, held by one :class:`Algorithm` each:

| name | model | chooses | recovers | reset (circle / room) |
| --- | --- | --- | --- | --- |
| ``rf_qd`` | yes | selection | yes | ``reset_margin`` outside / never |
| ``da_qd`` | yes | uniform | no | ``reset_margin`` outside / on collision |
| ``naive_da_qd`` | yes | uniform | no | never / never |
| ``vanilla_qd`` | no | variation | no | ``reset_margin`` outside / never |

* model: a dynamics ensemble is trained and QD in imagination fills the candidate buffer;
* chooses: ``selection`` runs the behaviour selection policy (safety constraint and
  prioritisation, :mod:`rfqd_jax.selection.policy`) over the buffer; ``uniform`` takes a
  uniformly random candidate; ``variation`` executes an Iso+LineDD offspring of the real
  archive directly;
* recovers: within ``arena.beta`` of the unsafe set, or after a collision, the recovery policy
  (:mod:`rfqd_jax.selection.recovery`) chooses instead;
* reset: when the emulated human puts the robot back (:mod:`rfqd_jax.algorithms.resets`).

Every algorithm starts with ``loop.random_init`` random gaits (RF-QD's recovery guards those
too), and a robot that stays down is reset whatever the rule.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from rfqd_jax.algorithms.resets import ResetRule


class Choosing(enum.Enum):
    """How an algorithm picks the next behaviour once its random initialisation is over."""

    SELECTION = "selection"
    """The behaviour selection policy over the candidate buffer (RF-QD)."""
    UNIFORM = "uniform"
    """A uniformly random candidate of the buffer (DA-QD)."""
    VARIATION = "variation"
    """An Iso+LineDD offspring of the real archive, no model (Vanilla-QD)."""


@dataclass(frozen=True)
class Algorithm:
    """One algorithm of the paper (hashable: a static argument of the jitted step).

    Attributes:
        name: the config's ``loop.algorithm``.
        uses_model: trains the ensemble and refills the candidate buffer by imagination.
        chooses: how it picks a behaviour after the random initialisation.
        recovers: runs the recovery policy near the unsafe set and after collisions.
        circle_reset: its emulated-reset rule in the circle arena.
        room_reset: its rule in the room.
    """

    name: str
    uses_model: bool
    chooses: Choosing
    recovers: bool
    circle_reset: ResetRule
    room_reset: ResetRule

    def reset_rule(self, arena_kind: str) -> ResetRule:
        """The rule in an arena of ``arena_kind`` (``circle`` or ``room``)."""
        return self.circle_reset if arena_kind == "circle" else self.room_reset


ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm("rf_qd", True, Choosing.SELECTION, True, ResetRule.OUTSIDE_MARGIN, ResetRule.NEVER),
        Algorithm("da_qd", True, Choosing.UNIFORM, False, ResetRule.OUTSIDE_MARGIN, ResetRule.ON_COLLISION),
        Algorithm("naive_da_qd", True, Choosing.UNIFORM, False, ResetRule.NEVER, ResetRule.NEVER),
        Algorithm("vanilla_qd", False, Choosing.VARIATION, False, ResetRule.OUTSIDE_MARGIN, ResetRule.NEVER),
    )
}
"""Every algorithm by its ``loop.algorithm`` name."""


def algorithm(name: str) -> Algorithm:
    """The algorithm called ``name``.

    Raises:
        KeyError: no such algorithm (the config's validation names the allowed ones first).
    """
    return ALGORITHMS[name]
