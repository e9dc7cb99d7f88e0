"""What the QD core asks of a repertoire's elites: uniform parents and the novelty of new descriptors."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

from rfqd_jax.qd.repertoire import Repertoire, is_filled
from rfqd_jax.types import Array, PRNGKey


def sample_cells(repertoire: Repertoire, key: PRNGKey, shape: tuple[int, ...]) -> Array:
    """Indices of filled cells drawn uniformly, with replacement.

    Args:
        repertoire: the archive.
        key: PRNG key.
        shape: output shape.

    Returns:
        int32 cell indices of ``shape``, meaningless if the repertoire is empty.
    """
    # The r-th filled cell is the first whose running count of filled cells exceeds r
    # (a binary search; far cheaper on CPU than compacting the filled cells with nonzero).
    running = jnp.cumsum(is_filled(repertoire), dtype=jnp.int32)
    draws = jax.random.randint(key, shape, 0, jnp.maximum(running[-1], 1))
    cells = jnp.searchsorted(running, draws, side="right").astype(jnp.int32)
    return jnp.minimum(cells, repertoire.num_cells - 1)


def parents_or_nan(repertoire: Repertoire, cells: Array) -> Array:
    """Genotypes of ``cells`` (..., ) -> (..., G); NaN everywhere if the repertoire is empty."""
    return jnp.where(jnp.any(is_filled(repertoire)), repertoire.genotypes[cells], jnp.nan)


@functools.partial(jax.jit, static_argnames="num")
def sample_parents(repertoire: Repertoire, key: PRNGKey, num: int) -> Array:
    """Genotypes drawn uniformly, with replacement, from the filled cells.

    Args:
        repertoire: the archive.
        key: PRNG key.
        num: n, the number of draws.

    Returns:
        (n, G) genotypes. If the repertoire is empty every row is NaN (which :func:`add`
        never accepts), so the caller must seed the archive first.
    """
    return parents_or_nan(repertoire, sample_cells(repertoire, key, (num,)))


def _squared_distances(queries: Array, descriptors: Array, filled: Array) -> Array:
    """(Q, N) squared distances of queries (Q, D) to descriptors (..., N, D); ``+inf`` where not ``filled`` (..., N)."""
    diff = queries[:, None, :] - descriptors
    return jnp.where(filled, jnp.sum(diff * diff, axis=-1), jnp.inf)


@functools.partial(jax.jit, static_argnames="k")
def novelty(repertoire: Repertoire, queries: Array, k: int) -> Array:
    """Mean Euclidean distance of each query to its k nearest filled descriptors.

    Exact, without a top-k over all N cells: the cells are cut into blocks of b ~ sqrt(N / k);
    the k blocks with the smallest per-block minimum hold k nearest cells (every cell nearer
    than the k-th smallest block minimum lies in one of them, and those k minima are k
    cells at most that far), so the top-k runs over those k * b cells. With N = 2,500 and
    k = 10: blocks of 16 cells, a top-k over 157 block minima, then over 160 cells per query.

    Args:
        repertoire: the archive.
        queries: (Q, D) descriptors.
        k: neighbours; if fewer than k cells are filled the mean is over all filled ones.

    Returns:
        (Q,) novelty; ``+inf`` for every query when the repertoire is empty.
    """
    num_cells = repertoire.num_cells
    k = min(k, num_cells)
    filled = is_filled(repertoire)
    size = max(1, round(math.sqrt(num_cells / k)))
    blocks = -(-num_cells // size)
    if k * size < num_cells:
        pad = blocks * size - num_cells
        descriptors = jnp.pad(repertoire.descriptors, ((0, pad), (0, 0)))
        padded = jnp.pad(filled, (0, pad))
        block_min = jnp.min(_squared_distances(queries, descriptors, padded).reshape(-1, blocks, size), axis=-1)
        nearest_blocks = jax.lax.top_k(-block_min, k)[1]
        cells = (nearest_blocks[:, :, None] * size + jnp.arange(size)).reshape(queries.shape[0], k * size)
        squared = _squared_distances(queries, descriptors[cells], padded[cells])
    else:
        squared = _squared_distances(queries, repertoire.descriptors, filled)
    nearest = jnp.sqrt(-jax.lax.top_k(-squared, k)[0])
    used = jnp.minimum(jnp.sum(filled, dtype=jnp.int32), k)
    total = jnp.sum(jnp.where(jnp.isfinite(nearest), nearest, 0.0), axis=-1)
    return jnp.where(used > 0, total / jnp.maximum(used, 1), jnp.inf)
