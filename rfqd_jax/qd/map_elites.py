"""MAP-Elites with any emitter and any scoring function: one generation, scanned or until enough additions.

A generation asks the emitter (:class:`~rfqd_jax.qd.emitter.Emitter`) for a batch, scores
it with a :data:`~rfqd_jax.qd.emitter.ScoringFn`, adds it to the archive and tells the
emitter what the archive took.

* :func:`step` runs the emission and the insertion as jitted functions and calls the scoring
  function as given, so it may be anything (a jitted MJX batch, a Python loop).
* :func:`fused_step` traces a whole generation into one jitted function and :func:`run` scans
  it over generations; both need a pure-JAX scoring function and compile once per scoring
  function object (pass the same object, not a fresh lambda).
* :func:`run_until` repeats generations in a ``lax.while_loop`` until enough solutions were
  added or a generation cap is reached; it is traced by its caller's jit, so its scoring
  function may close over traced arrays (QD in imagination scores with a model's weights).
* :func:`ask` / :func:`tell` serve the sequential reset-free loop: one Iso+LineDD offspring,
  fixed shapes, so repeated calls never recompile.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from rfqd_jax.qd.emitter import Emitter, EmitterState, Scores, ScoringFn
from rfqd_jax.qd.metrics import ArchiveStats, archive_stats
from rfqd_jax.qd.repertoire import AddStatus, Extras, Repertoire, add
from rfqd_jax.qd.variation import VariationParams, emit
from rfqd_jax.types import Array, PRNGKey


class MapElitesState(struct.PyTreeNode):
    """The archive, the emitter's state and the generation counter of a MAP-Elites run.

    Attributes:
        repertoire: the archive.
        emitter_state: the emitter's state (its PRNG key included).
        generation: () int32, generations done since :func:`start`.
        emitter: the emitter (static).
    """

    repertoire: Repertoire
    emitter_state: EmitterState
    generation: Array
    emitter: Emitter = struct.field(pytree_node=False)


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


def start(key: PRNGKey, repertoire: Repertoire, emitter: Emitter) -> MapElitesState:
    """A run on ``repertoire`` as it is (generation 0), the emitter initialised on it with ``key``."""
    return MapElitesState(repertoire, emitter.init(key, repertoire), jnp.zeros((), jnp.int32), emitter)


def init(
    key: PRNGKey, repertoire: Repertoire, genotypes: Array, scoring_fn: ScoringFn, emitter: Emitter
) -> tuple[MapElitesState, Array]:
    """Score initial genotypes (N, G), add them to ``repertoire``, then :func:`start` on it.

    Returns:
        The state and the (N,) int8 add status of the initial genotypes.
    """
    descriptors, fitnesses, valid, extras = scoring_fn(genotypes)
    repertoire, status = add(repertoire, genotypes, descriptors, fitnesses, extras, valid)
    return start(key, repertoire, emitter), status


@jax.jit
def _emit(state: MapElitesState) -> tuple[Array, EmitterState]:
    return state.emitter.emit(state.repertoire, state.emitter_state)


@jax.jit
def _insert(
    state: MapElitesState, emitter_state: EmitterState, genotypes: Array, scores: Scores
) -> tuple[MapElitesState, Array]:
    descriptors, fitnesses, valid, extras = scores
    repertoire, status = add(state.repertoire, genotypes, descriptors, fitnesses, extras, valid)
    emitter_state = state.emitter.state_update(emitter_state, repertoire, genotypes, scores, status)
    return state.replace(repertoire=repertoire, emitter_state=emitter_state, generation=state.generation + 1), status


def step(state: MapElitesState, scoring_fn: ScoringFn) -> tuple[MapElitesState, Array]:
    """One generation: jitted emission, ``scoring_fn`` called as given, jitted insertion and emitter update.

    Traced inside :func:`fused_step`, :func:`run` and :func:`run_until`, the same code becomes one function.

    Returns:
        The new state and the (B,) int8 add status of the batch.
    """
    genotypes, emitter_state = _emit(state)
    return _insert(state, emitter_state, genotypes, Scores(*scoring_fn(genotypes)))


@functools.partial(jax.jit, static_argnames="scoring_fn")
def fused_step(state: MapElitesState, scoring_fn: ScoringFn) -> tuple[MapElitesState, Array]:
    """One generation (emit + score + add + emitter update) as a single jitted function.

    Args:
        state: the run state.
        scoring_fn: pure-JAX scoring function (static: compiled once per function object).

    Returns:
        The new state and the (B,) int8 add status of the batch.
    """
    return step(state, scoring_fn)


@functools.partial(jax.jit, static_argnames=("scoring_fn", "num_generations"))
def run(state: MapElitesState, scoring_fn: ScoringFn, num_generations: int) -> tuple[MapElitesState, GenerationLog]:
    """``num_generations`` fused generations under one ``lax.scan``.

    Args:
        state: the run state.
        scoring_fn: pure-JAX scoring function (static).
        num_generations: T (static).

    Returns:
        The final state and a :class:`GenerationLog` with leading axis T.
    """

    def body(carry: MapElitesState, _: None) -> tuple[MapElitesState, GenerationLog]:
        carry, status = step(carry, scoring_fn)
        log = GenerationLog(
            stats=archive_stats(carry.repertoire),
            num_new=jnp.sum(status == AddStatus.NEW, dtype=jnp.int32),
            num_improved=jnp.sum(status == AddStatus.IMPROVED, dtype=jnp.int32),
        )
        return carry, log

    return jax.lax.scan(body, state, None, length=num_generations)


def run_until(
    state: MapElitesState, scoring_fn: ScoringFn, num_added: int | Array, max_generations: int | Array
) -> tuple[MapElitesState, Array, Array]:
    """Generations under one ``lax.while_loop`` until ``num_added`` additions or ``max_generations``.

    An addition is a batch entry that filled a cell or replaced its elite; the loop stops
    after the generation that brings the additions to ``num_added`` or more. Not jitted
    itself: call it inside a jitted function (the scoring function is traced there).

    Args:
        state: the run state.
        scoring_fn: pure-JAX scoring function; it may close over the caller's traced arrays.
        num_added: additions to stop at.
        max_generations: generations to stop at.

    Returns:
        The final state, the () int32 additions and the () int32 generations of this call.
    """
    first = state.generation

    def cond(carry: tuple[MapElitesState, Array]) -> Array:
        carry_state, added = carry
        return (added < num_added) & (carry_state.generation - first < max_generations)

    def body(carry: tuple[MapElitesState, Array]) -> tuple[MapElitesState, Array]:
        carry_state, added = carry
        carry_state, status = step(carry_state, scoring_fn)
        return carry_state, added + jnp.sum(status != AddStatus.NOT_ADDED)

    state, added = jax.lax.while_loop(cond, body, (state, jnp.zeros((), jnp.int32)))
    return state, added, state.generation - first


@functools.partial(jax.jit, static_argnames="variation")
def ask(key: PRNGKey, repertoire: Repertoire, variation: VariationParams = VariationParams()) -> Array:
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
