"""The emitter interface: what a MAP-Elites loop asks for genotypes and tells about them.

An emitter (in the spirit of QDax's ``Emitter``) is a frozen dataclass of static settings,
hashable, so that it can be a jit static argument or the static part of a pytree, with three
pure functions over pytrees, each jittable and vmappable::

    state = emitter.init(key, repertoire)
    genotypes, state = emitter.emit(repertoire, state)                    # ask: (B, G)
    d, f, v, x = scores = Scores(*scoring_fn(genotypes))
    repertoire, status = add(repertoire, genotypes, d, f, x, v)           # (B,) AddStatus
    state = emitter.state_update(state, repertoire, genotypes, scores, status)   # tell

The emitter state carries the emitter's own PRNG key: each emitter decides which random
draws one generation takes (one for Iso+LineDD offspring, two for CMA-ME's samples and
restarts), and a state is all that a resumed search needs.
:func:`rfqd_jax.qd.map_elites.step` is this generation; the implementations are
:class:`~rfqd_jax.qd.iso_line_dd_emitter.IsoLineDDEmitter` and
:class:`~rfqd_jax.qd.cma_me_emitter.CMAMEEmitter`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from rfqd_jax.qd.repertoire import Extras, Repertoire
from rfqd_jax.types import Array, PRNGKey

EmitterState = Any
"""A pytree: whatever an emitter keeps between generations, its PRNG key included."""


class Scores(NamedTuple):
    """What a scoring function says about a batch of B genotypes: what ``add`` needs besides them.

    Attributes:
        descriptors: (B, D).
        fitnesses: (B,).
        valid: (B,) bool; an invalid entry never enters the archive.
        extras: name -> (B, ...) for every key of the repertoire's extras.
    """

    descriptors: Array
    fitnesses: Array
    valid: Array
    extras: Extras


ScoringFn = Callable[[Array], tuple[Array, Array, Array, Extras]]
"""``genotypes (B, G) -> (descriptors (B, D), fitnesses (B,), valid (B,) bool, extras)``, the
fields of :class:`Scores` in order; ``extras`` matches the repertoire's extras."""


class Emitter(Protocol):
    """Proposes genotypes from the archive and learns from what the archive took."""

    @property
    def batch_size(self) -> int:
        """B, the genotypes of one :meth:`emit`."""
        ...

    def init(self, key: PRNGKey, repertoire: Repertoire) -> EmitterState:
        """The state to start from, given the archive the search starts on."""
        ...

    def emit(self, repertoire: Repertoire, state: EmitterState) -> tuple[Array, EmitterState]:
        """(B, G) genotypes to score, and the state that remembers having drawn them."""
        ...

    def state_update(
        self, state: EmitterState, repertoire: Repertoire, genotypes: Array, scores: Scores, status: Array
    ) -> EmitterState:
        """The state after the archive took the emitted batch.

        Args:
            state: the state :meth:`emit` returned with ``genotypes``.
            repertoire: the archive AFTER adding the batch.
            genotypes: (B, G) what :meth:`emit` returned.
            scores: the batch's :class:`Scores`.
            status: (B,) int8 :class:`~rfqd_jax.qd.repertoire.AddStatus` of each genotype.
        """
        ...
