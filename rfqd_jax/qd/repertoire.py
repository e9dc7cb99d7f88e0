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
import math
from collections.abc import Mapping, Sequence
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rfqd_jax.qd.centroids import grid_centroids, kmeans_centroids, nearest_centroid
from rfqd_jax.types import Array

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
