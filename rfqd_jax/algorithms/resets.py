"""Emulated manual resets of the baselines (paper sections 5.1 and 5.3).

Circle arena: every algorithm except naive DA-QD is put back at the start pose when it
ends a behaviour more than ``reset_margin`` outside the safe region (RF-QD is held to the
same rule, and the paper reports it never triggers). Room: only "DA-QD with resets" is
reset, on any collision; RF-QD, naive DA-QD and Vanilla-QD are never reset there.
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
