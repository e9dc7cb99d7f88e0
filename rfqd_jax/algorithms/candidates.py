"""The candidate buffer C = imagined repertoire minus real repertoire (paper Algorithm 1).

A fixed-capacity masked pytree, so selecting from it, removing from it and re-scoring it
never change shapes (no recompilation inside the loop).
"""

from __future__ import annotations

from functools import partial

import flax.struct
import jax
import jax.numpy as jnp

from rfqd_jax.arenas import Arena, signed_distance
from rfqd_jax.model.imagination import Prediction
from rfqd_jax.qd.elites import novelty
from rfqd_jax.qd.repertoire import Repertoire, is_filled
from rfqd_jax.selection.policy import CandidateView, Selection, SelectionParams, select
from rfqd_jax.state import compose_pose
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
        member_local_end_pose: (K, E, 3) each ensemble member's predicted end pose in the start
            frame (the risk measures' and the logs' worst member, :mod:`rfqd_jax.selection.risk`).
        member_position_var: (K, E) each member's predicted variance of its end position (m^2).
    """

    params: Array
    descriptor: Array
    fitness: Array
    disagreement: Array
    local_end_pose: Array
    mask: Array
    member_local_end_pose: Array
    member_position_var: Array

    @property
    def capacity(self) -> int:
        """Number of slots K."""
        return self.mask.shape[0]


def empty_candidates(capacity: int, members: int, genotype_dim: int = 36) -> CandidateBuffer:
    """A buffer of ``capacity`` empty slots for the predictions of ``members`` ensemble members."""
    return CandidateBuffer(
        params=jnp.zeros((capacity, genotype_dim), jnp.float32),
        descriptor=jnp.zeros((capacity, 2), jnp.float32),
        fitness=jnp.zeros((capacity,), jnp.float32),
        disagreement=jnp.zeros((capacity,), jnp.float32),
        local_end_pose=jnp.zeros((capacity, 3), jnp.float32),
        mask=jnp.zeros((capacity,), bool),
        member_local_end_pose=jnp.zeros((capacity, members, 3), jnp.float32),
        member_position_var=jnp.zeros((capacity, members), jnp.float32),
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

    When there are more than ``capacity``, the ones of highest predicted fitness are kept. The
    imagined repertoire holds the members' mean only: the buffer's member predictions are that
    mean (one member, no variance) until :func:`with_members` sets the ensemble's.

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
        member_local_end_pose=imagined.extras["local_end_pose"][order][:, None],
        member_position_var=jnp.zeros((capacity, 1), jnp.float32),
    )


def with_members(candidates: CandidateBuffer, prediction: Prediction) -> CandidateBuffer:
    """Candidates with the members' end poses (K, E, 3) and variances (K, E) of ``prediction``
    (:func:`~rfqd_jax.model.imagination.imagine` of their genotypes, ``with_variance``)."""
    return candidates.replace(
        member_local_end_pose=prediction.member_final_pose, member_position_var=prediction.member_position_var
    )


@jax.jit
def rescored(candidates: CandidateBuffer, prediction: Prediction) -> CandidateBuffer:
    """Candidates with the predictions (``with_variance``) of a retrained model; invalid predictions drop out."""
    return with_members(candidates, prediction).replace(
        descriptor=prediction.descriptor,
        fitness=prediction.fitness,
        disagreement=prediction.disagreement,
        local_end_pose=prediction.final_pose,
        mask=candidates.mask & prediction.valid,
    )


def predicted_ends(pose: Array, candidates: CandidateBuffer, index: Array, arena: Arena) -> tuple[Array, Array, Array]:
    """What the buffer predicts for slot ``index`` () executed from world ``pose`` (3,).

    Returns:
        Its world end pose (3,) at the members' mean, that of the member ending closest to the
        unsafe set (3,), and the mean's end pose in the start frame (3,).
    """
    local = candidates.local_end_pose[index]
    members = compose_pose(pose, candidates.member_local_end_pose[index])  # (E, 3)
    worst = members[jnp.argmin(signed_distance(arena, members[:, :2]))]
    return compose_pose(pose, local), worst, local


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
        member_local_end_pose=candidates.member_local_end_pose,
        member_position_var=candidates.member_position_var,
    )
    chosen = select(robot_pose, view, arena, params)
    remaining, genotype, disagreement = take(candidates, chosen.index)
    return chosen, remaining, genotype, disagreement


choose = jax.jit(select_and_take, static_argnames="novelty_k")
"""Jitted :func:`select_and_take`: the sequential loop's whole selection in one dispatch."""
