"""The paper's safety constraints: which candidates may be executed from the current state.

Every constraint is a margin over one signature, ``(s, s_next, eps_s, eps_next, grad_s) -> (C,)``,
and passes where the margin is positive (:class:`Constraint`):

* ``s`` (2,): current world position, ``s_next`` (C, 2): predicted world end positions;
* ``eps_s`` (): epsilon at ``s``, ``eps_next`` (C,): epsilon at each ``s_next``;
* ``grad_s`` (2,): gradient of epsilon at ``s``.

They are meant for a robot inside the safe region (``0 < eps_s``); outside it the caller
runs the recovery policy instead. :func:`get_constraint` resolves a
``SelectionConfig.constraint`` name to one of them in Python, outside ``jit``.

The gradient constraints compare the direction of motion with the direction of the
gradient through the cosine of their angle, with two degenerate cases:

* a candidate predicted not to move (``s_next == s``) has cosine 0: gradient-minimal
  accepts it, gradient-contextual only where ``eps_s * (1 - eps_s) <= 0``;
* where the gradient is exactly zero (the circle's centre, the empty room's centre:
  every direction is equally safe to first order) both gradient constraints accept
  every candidate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax.numpy as jnp

from rfqd_jax.types import Array

Margin = Callable[[Array, Array, Array, Array, Array], Array]


def _unit(v: Array) -> Array:
    """Unit vectors along the last axis; zero vectors stay zero."""
    norm = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return jnp.where(norm > 0, v / jnp.where(norm > 0, norm, 1.0), 0.0)


def gradient_cosine(s: Array, s_next: Array, grad_s: Array) -> Array:
    """Cosine (C,) between each predicted motion ``s_next - s`` (C, 2) and ``grad_s`` (2,) (paper eq. 4)."""
    return _unit(s_next - s) @ _unit(grad_s)


def _context(eps_s: Array) -> Array:
    """The contextual threshold ``eps(s) * (1 - eps(s))``: 0 at the border and at the safest point."""
    return eps_s * (1.0 - eps_s)


def minimal_margin(s: Array, s_next: Array, eps_s: Array, eps_next: Array, grad_s: Array) -> Array:
    """Minimal constraint's margin (C,): ``eps(s')``; a candidate passes where it is > 0."""
    return eps_next


def contextual_margin(s: Array, s_next: Array, eps_s: Array, eps_next: Array, grad_s: Array) -> Array:
    """Contextual constraint's margin (C,) (paper eq. 3): ``eps(s') - eps(s) * (1 - eps(s))``, passes > 0."""
    return eps_next - _context(eps_s)


FLAT_MARGIN = 2.0
"""The gradient constraints' margin where the gradient is zero: above any cosine margin (at most 1),
so every candidate passes there, and constant, so no risk measure takes it below 0."""


def _gradient_margin(threshold: Array, s: Array, s_next: Array, grad_s: Array) -> Array:
    """Cosine to the gradient minus ``threshold`` (C,), or :data:`FLAT_MARGIN` where the gradient is zero."""
    flat = jnp.all(grad_s == 0)
    return jnp.where(flat, FLAT_MARGIN, gradient_cosine(s, s_next, grad_s) - threshold)


def gradient_minimal_margin(s: Array, s_next: Array, eps_s: Array, eps_next: Array, grad_s: Array) -> Array:
    """Gradient-minimal constraint's margin (C,) (paper eq. 4): the cosine to ``grad eps(s)``, passes >= 0."""
    return _gradient_margin(jnp.zeros(()), s, s_next, grad_s)


def gradient_contextual_margin(s: Array, s_next: Array, eps_s: Array, eps_next: Array, grad_s: Array) -> Array:
    """Gradient-contextual constraint's margin (C,) (paper eq. 5): cosine minus ``eps(s) * (1 - eps(s))``, passes >= 0."""
    return _gradient_margin(_context(eps_s), s, s_next, grad_s)


@dataclass(frozen=True)
class Constraint:
    """A safety constraint: its margin and how the margin is judged.

    Calling it gives the (C,) bool mask of the candidates that pass. A constraint with a
    margin is judged on that margin alone (> 0 where ``strict``, >= 0 otherwise), so a
    risk measure (:mod:`rfqd_jax.selection.risk`) can judge a bound of the margin over the
    ensemble's members instead of the margin at their mean.

    Attributes:
        name: the ``selection.constraint`` value.
        margin: ``(s, s_next, eps_s, eps_next, grad_s) -> (C,)``, or None for a constraint
            that every candidate passes (``none``, and ``soft``, whose safety is in the score).
        strict: pass where the margin is > 0 (else >= 0).
    """

    name: str
    margin: Margin | None
    strict: bool = True

    def passes(self, margin: Array) -> Array:
        """(C,) bool: which margins (C,) pass."""
        return margin > 0 if self.strict else margin >= 0

    def __call__(self, s: Array, s_next: Array, eps_s: Array, eps_next: Array, grad_s: Array) -> Array:
        """(C,) bool: the candidates whose predicted end positions ``s_next`` (C, 2) pass."""
        if self.margin is None:
            return jnp.ones(eps_next.shape, bool)
        return self.passes(self.margin(s, s_next, eps_s, eps_next, grad_s))


none = Constraint("none", None)
"""No constraint: every candidate passes."""
minimal = Constraint("minimal", minimal_margin)
"""Minimal constraint: the predicted end state keeps ``eps(s') > 0``."""
contextual = Constraint("contextual", contextual_margin)
"""Contextual constraint (paper eq. 3): ``eps(s') > eps(s) * (1 - eps(s))``."""
gradient_minimal = Constraint("gradient_minimal", gradient_minimal_margin, strict=False)
"""Gradient-minimal constraint (paper eq. 4): motion within 90 degrees of ``grad eps(s)``."""
gradient_contextual = Constraint("gradient_contextual", gradient_contextual_margin, strict=False)
"""Gradient-contextual constraint (paper eq. 5): cosine to ``grad eps(s)`` >= ``eps(s) * (1 - eps(s))``."""
soft = Constraint("soft", None)
"""Soft constraint: no hard filter; safety enters the prioritisation score instead (:func:`safety_weight`)."""


SOFT_SAFETY_WEIGHT = 1.0
"""The soft constraint's safety term: its weight in the score when the configured safety weight is 0.

Safety in the score is all that makes ``soft`` differ from ``none``, so a zero weight (the
``novelty``, ``high_disagreement`` and ``low_disagreement`` prioritisations) would silently
turn it off."""


def safety_weight(name: str, configured: float) -> float:
    """The safety weight the prioritisation uses under constraint ``name``, given the ``configured`` one.

    :data:`SOFT_SAFETY_WEIGHT` for ``soft`` where ``configured`` is 0; ``configured`` otherwise.
    """
    return SOFT_SAFETY_WEIGHT if name == "soft" and configured == 0 else configured


CONSTRAINTS: dict[str, Constraint] = {c.name: c for c in (none, minimal, contextual, gradient_minimal, gradient_contextual, soft)}


def get_constraint(name: str) -> Constraint:
    """The constraint called ``name`` (a ``SelectionConfig.constraint`` value).

    Raises:
        ValueError: an unknown name; the message lists the allowed ones.
    """
    try:
        return CONSTRAINTS[name]
    except KeyError:
        raise ValueError(f"selection.constraint: {name!r} is not allowed; allowed: {', '.join(CONSTRAINTS)}") from None
