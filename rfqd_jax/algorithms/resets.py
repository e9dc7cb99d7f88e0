"""Emulated manual resets of the baselines (paper sections 5.1 and 5.3).

Circle arena: every algorithm except naive DA-QD is put back at the start pose when it
ends a behaviour more than ``reset_margin`` outside the safe region (RF-QD is held to the
same rule, and the paper reports it never triggers). Room: only "DA-QD with resets" is
reset, on any collision; RF-QD, naive DA-QD and Vanilla-QD are never reset there.

Whatever the rule, a robot that fell in ``loop.fall_reset_after`` behaviours in a row is
lying down (on its back, a gait moves it millimetres) and would learn nothing for the rest of
the run: the emulated human rights it, and that counts as a reset (the paper is silent; its
robot never fell).
"""

from __future__ import annotations

import enum


class ResetRule(enum.Enum):
    """When the emulated human puts the robot back at the start."""

    NEVER = "never"
    OUTSIDE_MARGIN = "outside_margin"
    ON_COLLISION = "on_collision"


def reset_rule(algorithm: str, arena_kind: str) -> ResetRule:
    """The rule of ``algorithm`` in an arena of ``arena_kind``."""
    if algorithm == "naive_da_qd":
        return ResetRule.NEVER
    if arena_kind == "circle":
        return ResetRule.OUTSIDE_MARGIN
    return ResetRule.ON_COLLISION if algorithm == "da_qd" else ResetRule.NEVER


def needs_reset(rule: ResetRule, signed_distance: float, margin: float, collided: bool) -> bool:
    """Whether the robot, ending at ``signed_distance`` from the unsafe set, is reset now."""
    if rule is ResetRule.OUTSIDE_MARGIN:
        return signed_distance < -margin
    if rule is ResetRule.ON_COLLISION:
        return collided
    return False


def stays_down(falls_in_a_row: int, after: int) -> bool:
    """Whether a robot that fell in the last ``falls_in_a_row`` behaviours is reset (``after`` 0: never)."""
    return after > 0 and falls_in_a_row >= after
