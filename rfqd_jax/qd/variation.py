"""Iso+LineDD variation (Vassiliades & Mouret 2018) with parents drawn from the archive."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from rfqd_jax.qd.elites import sample_cells
from rfqd_jax.qd.repertoire import Repertoire, is_filled
from rfqd_jax.types import Array, PRNGKey


@dataclass(frozen=True)
class VariationParams:
    """The two standard deviations of Iso+LineDD (hashable: a jit static argument).

    Attributes:
        iso_sigma: per-gene isotropic noise.
        line_sigma: step along the line between the two parents.
    """

    iso_sigma: float = 0.01
    line_sigma: float = 0.2


def iso_line_dd(key: PRNGKey, x: Array, y: Array, iso_sigma: float | Array, line_sigma: float | Array) -> Array:
    """z = x + N(0, iso_sigma^2 I) + N(0, line_sigma^2) (y - x), clipped to [0, 1].

    The isotropic noise is drawn per gene, the line noise once per offspring.

    Args:
        key: PRNG key.
        x: (B, G) first parents.
        y: (B, G) second parents.
        iso_sigma: standard deviation of the per-gene noise.
        line_sigma: standard deviation of the step along y - x.

    Returns:
        (B, G) offspring in [0, 1].
    """
    iso_key, line_key = jax.random.split(key)
    iso = jax.random.normal(iso_key, x.shape, x.dtype) * iso_sigma
    line = jax.random.normal(line_key, (x.shape[0], 1), x.dtype) * line_sigma
    return jnp.clip(x + iso + line * (y - x), 0.0, 1.0)


@functools.partial(jax.jit, static_argnames=("batch_size", "params"))
def emit(key: PRNGKey, repertoire: Repertoire, batch_size: int, params: VariationParams) -> Array:
    """A batch of Iso+LineDD offspring of parents drawn uniformly from the filled cells.

    Args:
        key: PRNG key.
        repertoire: the archive (an empty one gives NaN offspring, see :func:`sample_parents`).
        batch_size: B.
        params: iso_sigma and line_sigma.

    Returns:
        (B, G) offspring.
    """
    parents_key, noise_key = jax.random.split(key)
    cells = sample_cells(repertoire, parents_key, (2, batch_size))

    def vary() -> Array:
        # Two gathers, not one of 2B rows then slices: XLA:CPU fuses the former far better.
        x, y = repertoire.genotypes[cells[0]], repertoire.genotypes[cells[1]]
        return iso_line_dd(noise_key, x, y, params.iso_sigma, params.line_sigma)

    def no_parents() -> Array:
        return jnp.full((batch_size, repertoire.genotypes.shape[1]), jnp.nan, repertoire.genotypes.dtype)

    # The cond also materialises the offspring: without it XLA fuses their computation
    # (normal transform, gathers) into every consumer (scoring, checks, scatter) and redoes it.
    return jax.lax.cond(jnp.any(is_filled(repertoire)), vary, no_parents)
