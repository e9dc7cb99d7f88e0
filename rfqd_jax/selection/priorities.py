"""Prioritisation of the candidates that passed the safety constraint (paper, "Prioritization Metrics").

The score of a candidate is a weighted sum of three terms,

``score = w_safety * norm(eps(s')) + w_disagreement * norm(disagreement) + w_novelty * norm(novelty)``,

where ``norm`` is a min-max rescaling to [0, 1] over the VALID candidates only (in the
buffer and through the constraint); invalid candidates score ``-inf`` and never win.

Scales. Novelty (m, in descriptor space) and disagreement (model units) have arbitrary
scales, and the spread of ``eps(s')`` over a buffer depends on the arena and on how far
behaviours walk (0.5 m moves change epsilon by at most 0.25 in the 2 m circle), so a
weighted sum of raw values would let whichever term happens to spread most decide. After
min-max rescaling each term spans [0, 1] over the candidates actually in competition,
so the weights say how much each term's ranking counts: the paper's "equally weighted"
safety and low disagreement is ``safety_weight = 1, disagreement_weight = -1``. The
price: absolute magnitudes are lost (a buffer of equally safe candidates still spreads
its safety term over [0, 1]). A term that is constant over the valid candidates (e.g.
a single valid candidate) contributes 0.

A positive weight prefers high values, a negative weight low ones (e.g. the paper's
low-disagreement prioritisation is ``disagreement_weight < 0``). The paper's prioritisations
are named in :mod:`rfqd_jax.selection.prioritisations` (``selection.priority``).
"""

from __future__ import annotations

import flax.struct
import jax.numpy as jnp

from rfqd_jax.config import SelectionConfig
from rfqd_jax.selection.constraints import safety_weight
from rfqd_jax.types import Array


@flax.struct.dataclass
class PriorityWeights:
    """Weights () of the three prioritisation terms; positive prefers high values."""

    safety: Array
    disagreement: Array
    novelty: Array

    @classmethod
    def from_config(cls, config: SelectionConfig) -> PriorityWeights:
        """Weights of ``config``, with the safety term its constraint adds (:func:`~rfqd_jax.selection.constraints.safety_weight`)."""
        return cls(
            safety=jnp.float32(safety_weight(config.constraint, config.safety_weight)),
            disagreement=jnp.float32(config.disagreement_weight),
            novelty=jnp.float32(config.novelty_weight),
        )


def min_max(values: Array, valid: Array) -> Array:
    """Rescale ``values`` (C,) to [0, 1] over the entries where ``valid`` (C,) holds.

    Returns:
        (C,) rescaled values; 0 for invalid entries and everywhere when the valid
        values are all equal (or none is valid).
    """
    low = jnp.min(jnp.where(valid, values, jnp.inf))
    high = jnp.max(jnp.where(valid, values, -jnp.inf))
    spread = high - low
    ok = valid & (spread > 0)
    return jnp.where(ok, (values - low) / jnp.where(ok, spread, 1.0), 0.0)


def score(
    valid: Array, eps_next: Array, disagreement: Array, novelty: Array, weights: PriorityWeights
) -> Array:
    """Prioritisation score (C,) of each candidate; ``-inf`` where ``valid`` (C,) is False.

    Args:
        valid: (C,) candidates in the buffer that passed the safety constraint.
        eps_next: (C,) epsilon at each predicted end position (the safety term).
        disagreement: (C,) predicted model disagreement of each candidate.
        novelty: (C,) novelty of each candidate's predicted descriptor against the archive.
        weights: the three weights.
    """
    total = (
        weights.safety * min_max(eps_next, valid)
        + weights.disagreement * min_max(disagreement, valid)
        + weights.novelty * min_max(novelty, valid)
    )
    return jnp.where(valid, total, -jnp.inf)
