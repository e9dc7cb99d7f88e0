"""Emulated manual resets of the baselines (paper sections 5.1 and 5.3).

Circle arena: every algorithm except naive DA-QD is put back at the start pose when it
ends a behaviour more than ``reset_margin`` outside the safe region (RF-QD is held to the
same rule, and the paper reports it never triggers). Room: only "DA-QD with resets" is
reset, on any collision; RF-QD, naive DA-QD and Vanilla-QD are never reset there. Which rule
an algorithm follows is part of its entry in :mod:`rfqd_jax.algorithms.variants`.

Whatever the rule, a robot that fell in ``loop.fall_reset_after`` behaviours in a row is
lying down (on its back, a gait moves it millimetres) and would learn nothing for the rest of
the run: the emulated human rights it, and that counts as a reset (the paper is silent; its
robot never fell).
"""

from __future__ import annotations

import enum

import jax.numpy as jnp
import numpy as np

from rfqd_jax.types import Array


class ResetRule(enum.Enum):
    """When the emulated human puts the robot back at the start."""

    NEVER = "never"
    OUTSIDE_MARGIN = "outside_margin"
    ON_COLLISION = "on_collision"


def below(value: float) -> np.float32:
    """The smallest float32 ``t`` with ``x < t  <=>  x < value`` for every float32 ``x``.

    A jitted comparison of a float32 distance with a Python float rounds the float to float32
    first; comparing with this threshold instead decides exactly as the comparison of the
    distance, widened to float64, with ``value`` (what a run decided on the host).
    """
    t = np.float32(value)
    return t if float(t) >= value else np.nextafter(t, np.float32(np.inf))


def above(value: float) -> np.float32:
    """The largest float32 ``t`` with ``x > t  <=>  x > value`` for every float32 ``x`` (see :func:`below`)."""
    t = np.float32(value)
    return t if float(t) <= value else np.nextafter(t, np.float32(-np.inf))


def needs_reset(rule: ResetRule, signed_distance: Array, margin: float, collided: Array) -> Array:
    """() whether the robot, ending at ``signed_distance`` () from the unsafe set, is reset now (jittable).

    A NaN distance (a diverged behaviour ends nowhere) never resets.
    """
    if rule is ResetRule.OUTSIDE_MARGIN:
        return signed_distance < below(-margin)
    if rule is ResetRule.ON_COLLISION:
        return jnp.asarray(collided, bool)
    return jnp.zeros((), bool)


def stays_down(falls_in_a_row: Array, after: int) -> Array:
    """() whether a robot that fell in the last ``falls_in_a_row`` () behaviours is reset (``after`` 0: never)."""
    return jnp.asarray(after > 0) & (falls_in_a_row >= after)
