"""The Iso+LineDD emitter: B offspring of parents drawn uniformly from the archive (MAP-Elites, DA-QD).

Each generation splits the state's key once, ``key, draw = split(key)``, and emits
:func:`~rfqd_jax.qd.variation.emit` (``draw``); what the archive did with the offspring
changes nothing (:meth:`IsoLineDDEmitter.state_update` returns the state as it is).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
from flax import struct

from rfqd_jax.qd.emitter import Scores
from rfqd_jax.qd.repertoire import Repertoire
from rfqd_jax.qd.variation import VariationParams, emit
from rfqd_jax.types import Array, PRNGKey


class IsoLineDDState(struct.PyTreeNode):
    """Attributes: key: the PRNG key of the next generation's draws."""

    key: PRNGKey


@dataclass(frozen=True)
class IsoLineDDEmitter:
    """:class:`~rfqd_jax.qd.emitter.Emitter` of ``batch_size`` Iso+LineDD offspring per generation.

    Attributes:
        batch_size: B.
        variation: the two standard deviations.
    """

    batch_size: int = 200
    variation: VariationParams = VariationParams()

    def init(self, key: PRNGKey, repertoire: Repertoire) -> IsoLineDDState:
        """The key is the whole state; the archive is read at each :meth:`emit`."""
        return IsoLineDDState(key=key)

    def emit(self, repertoire: Repertoire, state: IsoLineDDState) -> tuple[Array, IsoLineDDState]:
        """(B, G) offspring (NaN if the archive is empty) and the state with the next key."""
        key, draw = jax.random.split(state.key)
        return emit(draw, repertoire, self.batch_size, self.variation), IsoLineDDState(key=key)

    def state_update(
        self, state: IsoLineDDState, repertoire: Repertoire, genotypes: Array, scores: Scores, status: Array
    ) -> IsoLineDDState:
        """Unchanged: the parents of the next batch are drawn from the archive as it is then."""
        return state
