"""MAP-Elites with Iso+LineDD: batched generations and a one-offspring ask/tell interface.

A scoring function maps a batch of genotypes to what :func:`~rfqd_jax.qd.repertoire.add`
needs: ``params (B, G) -> (descriptors (B, D), fitnesses (B,), valid (B,) bool, extras)``,
``extras`` a dict of (B, ...) arrays matching the repertoire's extras.

* :func:`step` runs emission and insertion as jitted functions and calls the scoring function
  as given, so it may be anything (a jitted MJX batch, a Python loop).
* :func:`fused_step` traces emission, scoring and insertion into one jitted function and
  :func:`run` scans it over generations; both need a pure-JAX scoring function and are
  compiled once per scoring function object (pass the same object, not a fresh lambda).
* :func:`ask` / :func:`tell` serve the sequential reset-free loop: one offspring, fixed shapes,
  so repeated calls never recompile.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from rfqd_jax.config import VariationConfig
from rfqd_jax.qd.metrics import ArchiveStats, archive_stats
from rfqd_jax.qd.repertoire import AddStatus, Extras, Repertoire, add
from rfqd_jax.qd.variation import emit
from rfqd_jax.types import Array, PRNGKey

ScoringFn = Callable[[Array], tuple[Array, Array, Array, Extras]]


class MapElitesState(struct.PyTreeNode):
    """The archive and generation counter of a batched MAP-Elites run.

    Attributes:
        repertoire: the archive.
        generation: () int32, generations done since :func:`init`.
        batch_size: offspring per generation, B (static).
        variation: Iso+LineDD settings (static).
    """

    repertoire: Repertoire
    generation: Array
    batch_size: int = struct.field(pytree_node=False, default=200)
    variation: VariationConfig = struct.field(pytree_node=False, default=VariationConfig())


class GenerationLog(struct.PyTreeNode):
    """Per-generation record of :func:`run` (each field has a leading generation axis T).

    Attributes:
        stats: archive statistics after each generation.
        num_new: (T,) int32 offspring that filled an empty cell.
        num_improved: (T,) int32 offspring that replaced an elite.
    """

    stats: ArchiveStats
    num_new: Array
    num_improved: Array


def init(
    repertoire: Repertoire,
    genotypes: Array,
    scoring_fn: ScoringFn,
    batch_size: int,
    variation: VariationConfig = VariationConfig(),
) -> tuple[MapElitesState, Array]:
    """Score initial genotypes (N, G) and add them to ``repertoire``.

    Returns:
        The state and the (N,) int8 add status of the initial genotypes.
    """
    descriptors, fitnesses, valid, extras = scoring_fn(genotypes)
    repertoire, status = add(repertoire, genotypes, descriptors, fitnesses, extras, valid)
    state = MapElitesState(repertoire, jnp.zeros((), jnp.int32), batch_size, variation)
    return state, status


@jax.jit
def _insert(
    state: MapElitesState, genotypes: Array, descriptors: Array, fitnesses: Array, valid: Array, extras: Extras
) -> tuple[MapElitesState, Array]:
    repertoire, status = add(state.repertoire, genotypes, descriptors, fitnesses, extras, valid)
    return state.replace(repertoire=repertoire, generation=state.generation + 1), status


def step(state: MapElitesState, key: PRNGKey, scoring_fn: ScoringFn) -> tuple[MapElitesState, Array]:
    """One generation: jitted emission, ``scoring_fn`` called as given, jitted insertion.

    Traced inside :func:`fused_step` and :func:`run`, the same code becomes one function.

    Returns:
        The new state and the (B,) int8 add status of the offspring.
    """
    offspring = emit(key, state.repertoire, state.batch_size, state.variation)
    descriptors, fitnesses, valid, extras = scoring_fn(offspring)
    return _insert(state, offspring, descriptors, fitnesses, valid, extras)


@functools.partial(jax.jit, static_argnames="scoring_fn")
def fused_step(state: MapElitesState, key: PRNGKey, scoring_fn: ScoringFn) -> tuple[MapElitesState, Array]:
    """One generation (emit + score + add) as a single jitted function.

    Args:
        state: the run state.
        key: PRNG key.
        scoring_fn: pure-JAX scoring function (static: compiled once per function object).

    Returns:
        The new state and the (B,) int8 add status of the offspring.
    """
    return step(state, key, scoring_fn)


@functools.partial(jax.jit, static_argnames=("scoring_fn", "num_generations"))
def run(
    state: MapElitesState, key: PRNGKey, scoring_fn: ScoringFn, num_generations: int
) -> tuple[MapElitesState, GenerationLog]:
    """``num_generations`` fused generations under one ``lax.scan``.

    Args:
        state: the run state.
        key: PRNG key, split once per generation.
        scoring_fn: pure-JAX scoring function (static).
        num_generations: T (static).

    Returns:
        The final state and a :class:`GenerationLog` with leading axis T.
    """

    def body(carry: MapElitesState, gen_key: PRNGKey) -> tuple[MapElitesState, GenerationLog]:
        carry, status = step(carry, gen_key, scoring_fn)
        log = GenerationLog(
            stats=archive_stats(carry.repertoire),
            num_new=jnp.sum(status == AddStatus.NEW, dtype=jnp.int32),
            num_improved=jnp.sum(status == AddStatus.IMPROVED, dtype=jnp.int32),
        )
        return carry, log

    return jax.lax.scan(body, state, jax.random.split(key, num_generations))


@functools.partial(jax.jit, static_argnames="variation")
def ask(key: PRNGKey, repertoire: Repertoire, variation: VariationConfig = VariationConfig()) -> Array:
    """One Iso+LineDD offspring of two parents drawn from the archive.

    Returns:
        (1, G) genotype (NaN if the archive is empty).
    """
    return emit(key, repertoire, 1, variation)


@jax.jit
def tell(
    repertoire: Repertoire,
    genotype: Array,
    descriptor: Array,
    fitness: Array,
    valid: Array,
    extras: Extras | None = None,
) -> tuple[Repertoire, Array]:
    """Add one evaluated genotype.

    Args:
        repertoire: the archive.
        genotype: (G,) or (1, G).
        descriptor: (D,) or (1, D).
        fitness: () or (1,).
        valid: () or (1,) bool.
        extras: name -> one entry's value (no batch axis), for every key of the repertoire's
            extras.

    Returns:
        The new repertoire and the () int8 :class:`AddStatus`.
    """
    batch_extras = {name: jnp.asarray(value)[None] for name, value in (extras or {}).items()}
    repertoire, status = add(
        repertoire,
        jnp.reshape(genotype, (1, -1)),
        jnp.reshape(descriptor, (1, -1)),
        jnp.reshape(fitness, (1,)),
        batch_extras,
        jnp.reshape(valid, (1,)),
    )
    return repertoire, status[0]
