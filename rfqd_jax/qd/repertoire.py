"""The MAP-Elites repertoire: one elite per cell of a grid or a CVT over descriptor space.

A :class:`Repertoire` is an immutable pytree; :func:`add` is one jitted pure function that
returns a new repertoire. Empty cells hold fitness ``-inf``; their genotype, descriptor and
extras rows are zeros and carry no meaning.

Cells. A grid splits each descriptor axis ``d`` of ``[lower_d, upper_d]`` into
``resolution_d`` equal half-open intervals (the last one closed); the cell index is computed
arithmetically, row-major (the last axis varies fastest), and the centroids are the cell
centres in that order. A CVT has centroids from k-means on seeded uniform samples of the
bounds; a descriptor belongs to its nearest centroid. In both kinds a descriptor outside the
bounds is clipped to the bounds before the lookup, so it lands in a border cell; the stored
descriptor is the one given, unclipped.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rfqd_jax.types import Array, PRNGKey

Extras = dict[str, Array]


class AddStatus(enum.IntEnum):
    """What :func:`add` did with one batch entry."""

    NOT_ADDED = 0
    IMPROVED = 1
    NEW = 2


class Repertoire(struct.PyTreeNode):
    """One elite per cell.

    Attributes:
        genotypes: (C, G) elite genotypes.
        fitnesses: (C,) elite fitnesses; ``-inf`` marks an empty cell.
        descriptors: (C, D) elite descriptors as measured (not clipped).
        centroids: (C, D) cell centres (grid) or k-means centroids (CVT).
        extras: per-cell payload carried with the elite, each array with leading axis C.
        kind: ``"grid"`` or ``"cvt"``; selects the cell lookup (static).
        resolution: cells per descriptor axis for a grid, ``()`` for a CVT (static).
        lower: (D,) lower descriptor bounds (static).
        upper: (D,) upper descriptor bounds (static).
    """

    genotypes: Array
    fitnesses: Array
    descriptors: Array
    centroids: Array
    extras: Extras
    kind: Literal["grid", "cvt"] = struct.field(pytree_node=False, default="grid")
    resolution: tuple[int, ...] = struct.field(pytree_node=False, default=())
    lower: tuple[float, ...] = struct.field(pytree_node=False, default=())
    upper: tuple[float, ...] = struct.field(pytree_node=False, default=())

    @property
    def num_cells(self) -> int:
        """Number of cells C."""
        return self.fitnesses.shape[0]


def _bounds(
    lower: float | Sequence[float], upper: float | Sequence[float], dim: int
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    lo = tuple(float(v) for v in np.broadcast_to(np.asarray(lower, dtype=np.float64), (dim,)))
    hi = tuple(float(v) for v in np.broadcast_to(np.asarray(upper, dtype=np.float64), (dim,)))
    if any(not (math.isfinite(a) and math.isfinite(b) and a < b) for a, b in zip(lo, hi)):
        raise ValueError(f"descriptor bounds must be finite with lower < upper, got {lo} and {hi}")
    return lo, hi


def _empty(
    centroids: Array,
    genotype_dim: int,
    extras: Mapping[str, jax.typing.ArrayLike] | None,
    **static: object,
) -> Repertoire:
    num_cells, dim = centroids.shape
    extras_arrays = {
        name: jnp.zeros((num_cells, *jnp.shape(value)), dtype=jnp.asarray(value).dtype)
        for name, value in (extras or {}).items()
    }
    return Repertoire(
        genotypes=jnp.zeros((num_cells, genotype_dim), dtype=jnp.float32),
        fitnesses=jnp.full((num_cells,), -jnp.inf, dtype=jnp.float32),
        descriptors=jnp.zeros((num_cells, dim), dtype=jnp.float32),
        centroids=centroids,
        extras=extras_arrays,
        **static,
    )


def grid_centroids(resolution: Sequence[int], lower: Sequence[float], upper: Sequence[float]) -> Array:
    """Cell centres of a grid, row-major (last axis fastest).

    Returns:
        (prod(resolution), D) centres.
    """
    axes = [
        lo + (np.arange(n, dtype=np.float64) + 0.5) * (hi - lo) / n
        for n, lo, hi in zip(resolution, lower, upper)
    ]
    mesh = np.meshgrid(*axes, indexing="ij")
    return jnp.asarray(np.stack([m.reshape(-1) for m in mesh], axis=-1), dtype=jnp.float32)


def grid_repertoire(
    resolution: Sequence[int],
    genotype_dim: int,
    lower: float | Sequence[float] = -1.5,
    upper: float | Sequence[float] = 1.5,
    extras: Mapping[str, jax.typing.ArrayLike] | None = None,
) -> Repertoire:
    """An empty grid repertoire.

    Args:
        resolution: cells per descriptor axis; D = len(resolution).
        genotype_dim: G.
        lower: lower bound, scalar or (D,).
        upper: upper bound, scalar or (D,).
        extras: name -> one entry's value; only its shape and dtype are used, each stored
            as zeros of shape (C, *value.shape).

    Returns:
        A repertoire with C = prod(resolution) empty cells.
    """
    resolution = tuple(int(n) for n in resolution)
    if not resolution or any(n < 1 for n in resolution):
        raise ValueError(f"grid resolution must be positive integers, got {resolution}")
    lo, hi = _bounds(lower, upper, len(resolution))
    return _empty(
        grid_centroids(resolution, lo, hi), genotype_dim, extras, kind="grid", resolution=resolution, lower=lo, upper=hi
    )


def nearest_centroid(points: Array, centroids: Array) -> Array:
    """Index of the nearest centroid of each point (squared distance by one matmul).

    Args:
        points: (N, D).
        centroids: (C, D).

    Returns:
        (N,) int32 indices; ties go to the lowest index.
    """
    # ||p||^2 is the same for every centroid of a row, so argmin(||c||^2 - 2 p.c) suffices.
    # Full float32 precision: GPUs default to TF32 matmuls, whose 10-bit mantissa picks wrong
    # neighbours (seen on an H100: k-means then left duplicate centroids).
    cross = jnp.matmul(points, centroids.T, precision=jax.lax.Precision.HIGHEST)
    scores = jnp.sum(centroids * centroids, axis=-1)[None, :] - 2.0 * cross
    return jnp.argmin(scores, axis=-1).astype(jnp.int32)


def _chunked_nearest(points: Array, centroids: Array, chunk: int) -> Array:
    num = points.shape[0]
    pad = (-num) % chunk
    padded = jnp.concatenate([points, jnp.zeros((pad, points.shape[1]), points.dtype)])
    labels = jax.lax.map(lambda block: nearest_centroid(block, centroids), padded.reshape(-1, chunk, points.shape[1]))
    return labels.reshape(-1)[:num]


def kmeans_centroids(samples: Array, num_centroids: int, iterations: int) -> Array:
    """Lloyd's k-means, initialised with the first ``num_centroids`` samples.

    Args:
        samples: (N, D) with N >= num_centroids.
        num_centroids: C.
        iterations: Lloyd iterations; a centroid that loses all its samples stays put.

    Returns:
        (C, D) centroids.
    """
    chunk = max(1, min(samples.shape[0], 2**22 // num_centroids))

    def lloyd(_: int, centroids: Array) -> Array:
        labels = _chunked_nearest(samples, centroids, chunk)
        sums = jax.ops.segment_sum(samples, labels, num_segments=num_centroids)
        counts = jax.ops.segment_sum(jnp.ones(samples.shape[0], samples.dtype), labels, num_segments=num_centroids)
        return jnp.where(counts[:, None] > 0, sums / jnp.maximum(counts, 1.0)[:, None], centroids)

    return jax.lax.fori_loop(0, iterations, lloyd, samples[:num_centroids])


def cvt_repertoire(
    num_centroids: int,
    num_samples: int,
    genotype_dim: int,
    lower: Sequence[float] = (-1.5, -1.5),
    upper: Sequence[float] = (1.5, 1.5),
    seed: int = 0,
    extras: Mapping[str, jax.typing.ArrayLike] | None = None,
    iterations: int = 25,
) -> Repertoire:
    """An empty CVT repertoire; centroids from k-means on ``num_samples`` uniform samples.

    The centroids depend only on (num_centroids, num_samples, bounds, seed, iterations) and
    the platform's float arithmetic.

    Args:
        num_centroids: C.
        num_samples: uniform samples of the bounds fed to k-means (>= C).
        genotype_dim: G.
        lower: (D,) lower bounds; D = len(lower).
        upper: (D,) upper bounds.
        seed: seed of the uniform samples.
        extras: as in :func:`grid_repertoire`.
        iterations: Lloyd iterations.

    Returns:
        A repertoire with C empty cells.
    """
    if num_samples < num_centroids:
        raise ValueError(f"cvt needs at least as many samples as centroids, got {num_samples} < {num_centroids}")
    lo, hi = _bounds(lower, upper, len(lower))
    # On the host CPU: GPU scatter-adds (segment_sum) are not deterministic, and the same seed
    # must give the same cells on every machine.
    with jax.default_device(jax.local_devices(backend="cpu")[0]):
        samples = jax.random.uniform(
            jax.random.key(seed), (num_samples, len(lo)), minval=jnp.asarray(lo), maxval=jnp.asarray(hi)
        )
        centroids = np.asarray(jax.jit(kmeans_centroids, static_argnums=(1, 2))(samples, num_centroids, iterations))
    centroids = jnp.asarray(centroids)
    return _empty(centroids, genotype_dim, extras, kind="cvt", resolution=(), lower=lo, upper=hi)


@dataclass(frozen=True)
class RepertoireSpec:
    """The layout of an archive: a grid of ``resolution`` cells or a CVT of ``num_centroids``.

    Attributes:
        kind: ``"grid"`` or ``"cvt"``.
        resolution: cells per descriptor axis of a grid; its length is D for both kinds.
        num_centroids: C of a CVT.
        cvt_samples: uniform samples k-means places a CVT's centroids by.
    """

    kind: Literal["grid", "cvt"] = "grid"
    resolution: tuple[int, ...] = (50, 50)
    num_centroids: int = 2500
    cvt_samples: int = 50_000


def repertoire_from_spec(
    spec: RepertoireSpec,
    genotype_dim: int,
    descriptor_bound: float = 1.5,
    seed: int = 0,
    extras: Mapping[str, jax.typing.ArrayLike] | None = None,
) -> Repertoire:
    """An empty repertoire over ``[-descriptor_bound, descriptor_bound]^D``, D = len(spec.resolution).

    Args:
        spec: the layout (any object with :class:`RepertoireSpec`'s four fields).
        genotype_dim: G.
        descriptor_bound: half-width of the descriptor box.
        seed: CVT sample seed (unused by a grid).
        extras: as in :func:`grid_repertoire`.
    """
    dim = len(spec.resolution)
    lower, upper = (-descriptor_bound,) * dim, (descriptor_bound,) * dim
    if spec.kind == "grid":
        return grid_repertoire(spec.resolution, genotype_dim, lower, upper, extras)
    return cvt_repertoire(spec.num_centroids, spec.cvt_samples, genotype_dim, lower, upper, seed, extras)


def cell_index(repertoire: Repertoire, descriptors: Array) -> Array:
    """Cell of each descriptor, after clipping it to the bounds.

    Args:
        repertoire: gives the cell layout.
        descriptors: (B, D).

    Returns:
        (B,) int32 cell indices in [0, C).
    """
    lower = jnp.asarray(repertoire.lower, descriptors.dtype)
    upper = jnp.asarray(repertoire.upper, descriptors.dtype)
    clipped = jnp.clip(descriptors, lower, upper)
    if repertoire.kind == "cvt":
        return nearest_centroid(clipped, repertoire.centroids)
    resolution = jnp.asarray(repertoire.resolution, descriptors.dtype)
    per_axis = jnp.floor((clipped - lower) / (upper - lower) * resolution).astype(jnp.int32)
    flat = jnp.ravel_multi_index(tuple(per_axis.T), repertoire.resolution, mode="clip")
    return flat.astype(jnp.int32)


def is_filled(repertoire: Repertoire) -> Array:
    """(C,) bool, True where a cell holds an elite."""
    return repertoire.fitnesses > -jnp.inf


def num_filled(repertoire: Repertoire) -> Array:
    """() int32, the number of filled cells."""
    return jnp.sum(is_filled(repertoire), dtype=jnp.int32)


@jax.jit
def add(
    repertoire: Repertoire,
    genotypes: Array,
    descriptors: Array,
    fitnesses: Array,
    extras: Extras | None = None,
    valid: Array | None = None,
) -> tuple[Repertoire, Array]:
    """Try to insert a batch of B evaluated genotypes.

    An entry is a candidate if it is valid and its genotype, descriptor and fitness are all
    finite. Per cell, the candidate of highest fitness wins the batch (a tie goes to the lowest
    batch index); the winner replaces the incumbent only if its fitness is strictly higher.

    Args:
        repertoire: the current archive.
        genotypes: (B, G).
        descriptors: (B, D).
        fitnesses: (B,).
        extras: name -> (B, ...) for every key of ``repertoire.extras`` (None if it has none).
        valid: (B,) bool; None means all valid.

    Returns:
        The new repertoire and a (B,) int8 :class:`AddStatus` per entry (NEW if the cell was
        empty, IMPROVED if an elite was replaced, NOT_ADDED otherwise, including entries that
        lost their cell inside the batch).
    """
    extras = {} if extras is None else extras
    if set(extras) != set(repertoire.extras):
        raise ValueError(f"extras keys {sorted(extras)} do not match the repertoire's {sorted(repertoire.extras)}")
    batch = fitnesses.shape[0]
    num_cells = repertoire.num_cells
    ok = (
        jnp.isfinite(fitnesses)
        & jnp.all(jnp.isfinite(descriptors), axis=-1)
        & jnp.all(jnp.isfinite(genotypes), axis=-1)
    )
    if valid is not None:
        ok = ok & valid
    cells = cell_index(repertoire, jnp.where(ok[:, None], descriptors, 0.0))
    candidate = jnp.where(ok, fitnesses, -jnp.inf)
    best = jax.ops.segment_max(candidate, cells, num_segments=num_cells)
    order = jnp.arange(batch, dtype=jnp.int32)
    first_best = jax.ops.segment_min(
        jnp.where(ok & (candidate == best[cells]), order, batch), cells, num_segments=num_cells
    )
    incumbent = repertoire.fitnesses[cells]
    wins = ok & (first_best[cells] == order) & (candidate > incumbent)
    target = jnp.where(wins, cells, num_cells)

    def put(table: Array, rows: Array) -> Array:
        return table.at[target].set(rows.astype(table.dtype), mode="drop", unique_indices=True)

    new = repertoire.replace(
        genotypes=put(repertoire.genotypes, genotypes),
        fitnesses=put(repertoire.fitnesses, fitnesses),
        descriptors=put(repertoire.descriptors, descriptors),
        extras={name: put(table, extras[name]) for name, table in repertoire.extras.items()},
    )
    status = jnp.where(
        wins, jnp.where(incumbent == -jnp.inf, AddStatus.NEW, AddStatus.IMPROVED), AddStatus.NOT_ADDED
    ).astype(jnp.int8)
    return new, status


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
