"""Risk measures: how a candidate's predicted end position is judged from the ensemble's spread.

The paper judges a candidate by the ensemble's MEAN predicted end position. Near the border a
mean inside can hide members that end outside, and a candidate that passes the constraint can
still take the robot out. A risk measure turns a quantity of the end position ``f(s')`` (a
constraint's margin, :mod:`rfqd_jax.selection.constraints`, or epsilon for the safety term and
the fallback) into one number per candidate from the E members' predicted end positions:

* ``mean``: ``f`` at the members' mean end position (the paper);
* ``worst_member``: the lowest ``f`` over the members, so a candidate passes a constraint only
  if every member's end position passes it;
* ``lcb``: a lower confidence bound ``mean_m f(s'_m) - kappa * sqrt(var_m f(s'_m) + mean_m
  |grad f(s'_m)|^2 sigma_m^2)``: the members' spread (epistemic) plus each member's predicted
  variance of its end position ``sigma_m^2`` (aleatoric, :func:`~rfqd_jax.model.imagination.imagine`
  with ``with_variance``) carried through ``f`` to first order.

``selection.risk`` names the measure, ``selection.kappa`` is the bound's width.
"""

from __future__ import annotations

from typing import Callable

import flax.struct
import jax
import jax.numpy as jnp

from rfqd_jax.types import Array

MEAN, WORST_MEMBER, LCB = "mean", "worst_member", "lcb"
RISKS = (MEAN, WORST_MEMBER, LCB)
"""The ``selection.risk`` names."""


@flax.struct.dataclass
class RiskParams:
    """A risk measure; ``measure`` is static (changing it recompiles).

    Attributes:
        measure: one of :data:`RISKS`.
        kappa: () width of the ``lcb`` bound in standard deviations (unused otherwise).
    """

    measure: str = flax.struct.field(pytree_node=False)
    kappa: Array


def judged(f: Callable[[Array], Array], member_xy: Array, member_var: Array, risk: RiskParams) -> Array:
    """(C,) the measure ``risk`` of ``f`` over the members' end positions; not for ``mean``.

    Args:
        f: position (2,) -> () quantity; higher is safer.
        member_xy: (C, E, 2) each member's predicted world end position.
        member_var: (C, E) each member's predicted variance of its end position (m^2, per axis).
        risk: ``worst_member`` or ``lcb``.
    """
    if risk.measure not in (WORST_MEMBER, LCB):
        raise ValueError(f"selection.risk: {risk.measure!r} is judged at the mean position, not over members")
    if risk.measure == WORST_MEMBER:
        return jnp.min(jax.vmap(jax.vmap(f))(member_xy), axis=1)
    values, grads = jax.vmap(jax.vmap(jax.value_and_grad(f)))(member_xy)  # (C, E), (C, E, 2)
    # a margin's gradient is undefined where it is degenerate (a member predicted not to move)
    grads = jnp.nan_to_num(grads, nan=0.0, posinf=0.0, neginf=0.0)
    aleatoric = jnp.mean(jnp.sum(grads**2, axis=-1) * member_var, axis=1)
    return jnp.mean(values, axis=1) - risk.kappa * jnp.sqrt(jnp.var(values, axis=1) + aleatoric)

