"""The candidate buffer C = imagined repertoire minus real repertoire (paper Algorithm 1).

A fixed-capacity masked pytree, so selecting from it, removing from it and re-scoring it
never change shapes (no recompilation inside the loop).
"""

from __future__ import annotations

from functools import partial

import flax.struct
import jax
import jax.numpy as jnp

from rfqd_jax.arenas import Arena
from rfqd_jax.model.imagination import Prediction
from rfqd_jax.qd.elites import novelty
from rfqd_jax.qd.repertoire import Repertoire, is_filled
from rfqd_jax.selection.policy import CandidateView, Selection, SelectionParams, select
from rfqd_jax.types import Array


@flax.struct.dataclass
class CandidateBuffer:
    """K slots of imagined behaviours waiting to be executed.

    Attributes:
        params: (K, 36) genotypes.
        descriptor: (K, 2) predicted descriptor.
        fitness: (K,) predicted fitness.
        disagreement: (K,) predicted model disagreement (paper eq. 1).
        local_end_pose: (K, 3) predicted end pose in the behaviour's start frame.
        mask: (K,) slot holds a candidate not yet executed.
    """

    params: Array
    descriptor: Array
    fitness: Array
    disagreement: Array
    local_end_pose: Array
    mask: Array

    @property
    def capacity(self) -> int:
        """Number of slots K."""
        return self.mask.shape[0]


def empty_candidates(capacity: int, genotype_dim: int = 36) -> CandidateBuffer:
    """A buffer of ``capacity`` empty slots."""
    return CandidateBuffer(
        params=jnp.zeros((capacity, genotype_dim), jnp.float32),
        descriptor=jnp.zeros((capacity, 2), jnp.float32),
        fitness=jnp.zeros((capacity,), jnp.float32),
        disagreement=jnp.zeros((capacity,), jnp.float32),
        local_end_pose=jnp.zeros((capacity, 3), jnp.float32),
        mask=jnp.zeros((capacity,), bool),
    )


def new_elites(imagined: Repertoire, real: Repertoire) -> Array:
    """(C,) the cells of ``imagined`` that hold an imagined solution: filled, and empty or different in ``real``.

    The imagined repertoire starts as a copy of the real one, so a cell whose genotype
    differs (or that is empty in the real one) was filled or improved in imagination.
    """
    changed = jnp.any(imagined.genotypes != real.genotypes, axis=-1) | ~is_filled(real)
    return is_filled(imagined) & changed


@partial(jax.jit, static_argnames="capacity")
def candidates_from_imagination(imagined: Repertoire, real: Repertoire, capacity: int) -> CandidateBuffer:
    """Elites of ``imagined`` that the real repertoire does not hold (:func:`new_elites`), up to ``capacity``.

    When there are more than ``capacity``, the ones of highest predicted fitness are kept.

    Args:
        imagined: repertoire after QD in imagination; extras ``disagreement`` (C,) and
            ``local_end_pose`` (C, 3).
        real: the real repertoire it was copied from.
        capacity: K.
    """
    new = new_elites(imagined, real)
    order = jnp.argsort(jnp.where(new, -imagined.fitnesses, jnp.inf))[:capacity]
    return CandidateBuffer(
        params=imagined.genotypes[order],
        descriptor=imagined.descriptors[order],
        fitness=imagined.fitnesses[order],
        disagreement=imagined.extras["disagreement"][order],
        local_end_pose=imagined.extras["local_end_pose"][order],
        mask=new[order],
    )


@jax.jit
def rescored(candidates: CandidateBuffer, prediction: Prediction) -> CandidateBuffer:
    """Candidates with the predictions of a retrained model; invalid predictions drop out."""
    return candidates.replace(
        descriptor=prediction.descriptor,
        fitness=prediction.fitness,
        disagreement=prediction.disagreement,
        local_end_pose=prediction.final_pose,
        mask=candidates.mask & prediction.valid,
    )


@jax.jit
def take(candidates: CandidateBuffer, index: Array) -> tuple[CandidateBuffer, Array, Array]:
    """Remove slot ``index`` (); returns the buffer, its genotype (36,) and disagreement ()."""
    return candidates.replace(mask=candidates.mask.at[index].set(False)), candidates.params[index], candidates.disagreement[index]


def select_and_take(
    robot_pose: Array, candidates: CandidateBuffer, real: Repertoire, arena: Arena, params: SelectionParams, novelty_k: int
) -> tuple[Selection, CandidateBuffer, Array, Array]:
    """RF-QD's choice from the buffer: novelty against the real archive, the policy, ``take``.

    Traced inside the caller's jit (one dispatch per real step, see :func:`choose`).

    Args:
        robot_pose: (3,) current world pose.
        candidates: the buffer (K slots, at least one filled).
        real: the real repertoire the novelty of each candidate's descriptor is measured against.
        arena: the safe region.
        params: constraint, weights and beta of the policy.
        novelty_k: neighbours of the novelty score.

    Returns:
        The selection, the buffer without the chosen slot, its genotype (36,) and predicted
        disagreement (). A caller that recovers instead (``fallback``) keeps the old buffer.
    """
    view = CandidateView(
        local_end_pose=candidates.local_end_pose,
        disagreement=candidates.disagreement,
        novelty=novelty(real, candidates.descriptor, novelty_k),
        mask=candidates.mask,
    )
    chosen = select(robot_pose, view, arena, params)
    remaining, genotype, disagreement = take(candidates, chosen.index)
    return chosen, remaining, genotype, disagreement


choose = jax.jit(select_and_take, static_argnames="novelty_k")
"""Jitted :func:`select_and_take`: the sequential loop's whole selection in one dispatch."""
