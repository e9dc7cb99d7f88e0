"""Summary statistics of a repertoire."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from rfqd_jax.qd.repertoire import Repertoire, is_filled
from rfqd_jax.types import Array


@struct.dataclass
class ArchiveStats:
    """Scalars describing a repertoire.

    Attributes:
        qd_score: sum over filled cells of (fitness + offset); with fitnesses in [-pi, 0] and
            the default offset pi every filled cell adds a non-negative amount.
        coverage: filled cells / total cells, in [0, 1].
        max_fitness: best fitness in the archive; ``-inf`` when empty.
        num_filled: number of filled cells (int32).
    """

    qd_score: Array
    coverage: Array
    max_fitness: Array
    num_filled: Array


@jax.jit
def archive_stats(repertoire: Repertoire, fitness_offset: float | Array = math.pi) -> ArchiveStats:
    """:class:`ArchiveStats` of ``repertoire``; ``fitness_offset`` is added per filled cell."""
    filled = is_filled(repertoire)
    count = jnp.sum(filled, dtype=jnp.int32)
    return ArchiveStats(
        qd_score=jnp.sum(jnp.where(filled, repertoire.fitnesses + fitness_offset, 0.0)),
        coverage=count / repertoire.num_cells,
        max_fitness=jnp.max(repertoire.fitnesses),
        num_filled=count,
    )
