"""Centroids of a repertoire's cells: a grid's cell centres, k-means (CVT) centroids, nearest-centroid lookup.

Pure array functions (no repertoire): :mod:`rfqd_jax.qd.repertoire` builds its layouts and
looks up cells with them.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.types import Array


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
