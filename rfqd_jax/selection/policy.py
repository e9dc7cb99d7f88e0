"""The behaviour selection policy: one jitted step from candidate buffer to chosen behaviour.

``select`` follows the "s is safe" branch of Algorithm 1: map every candidate's
predicted end pose through the robot's current pose, keep the candidates that pass the
safety constraint, and take the one with the highest prioritisation score. The risk measure
(:mod:`rfqd_jax.selection.risk`, ``selection.risk``) says whether the constraint, the safety
term and the fallback judge the members' mean end position (the paper) or a bound over the
members.

Fallback (the paper is silent): when no candidate passes the constraint, ``select``
takes the SAFEST candidate of the buffer (highest predicted ``eps(s')`` as the risk measure
judges it) and sets
``Selection.fallback`` so the caller can count it. With
``SelectionConfig.fallback == "recovery"`` the caller runs
:func:`rfqd_jax.selection.recovery.recover` on the real archive instead whenever the
flag is set. The caller owns the buffer: it removes the executed candidate with
:func:`remove`, and it must not call ``select`` on an empty buffer (Algorithm 1 refills
it first); with no candidate at all the result is index 0 with ``fallback`` set.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from rfqd_jax.arenas import Arena, epsilon, epsilon_gradient
from rfqd_jax.config import SelectionConfig
from rfqd_jax.selection.constraints import get_constraint
from rfqd_jax.selection.priorities import PriorityWeights, score
from rfqd_jax.selection.risk import MEAN, RiskParams, judged
from rfqd_jax.state import compose_pose
from rfqd_jax.types import Array


@flax.struct.dataclass
class CandidateView:
    """What the policy needs to know about the C slots of the candidate buffer.

    Attributes:
        local_end_pose: (C, 3) predicted end pose (x, y, yaw) in the behaviour's start
            frame, i.e. relative to the robot when it starts the behaviour.
        disagreement: (C,) predicted model disagreement.
        novelty: (C,) novelty of the predicted descriptor against the real archive.
        mask: (C,) which slots hold a candidate.
        member_local_end_pose: (C, E, 3) each member's predicted end pose in the start frame.
        member_position_var: (C, E) each member's predicted variance of its end position (m^2).
    """

    local_end_pose: Array
    disagreement: Array
    novelty: Array
    mask: Array
    member_local_end_pose: Array
    member_position_var: Array


@flax.struct.dataclass
class SelectionParams:
    """Settings of the policy; only ``constraint`` is static (changing it recompiles).

    Attributes:
        constraint: a name of :data:`rfqd_jax.selection.constraints.CONSTRAINTS`.
        weights: prioritisation weights.
        beta: () epsilon offset (m), below ``arena.max_distance``.
        risk: how a candidate's end position is judged from the members' (static measure).
    """

    constraint: str = flax.struct.field(pytree_node=False)
    weights: PriorityWeights
    beta: Array
    risk: RiskParams

    @classmethod
    def from_config(cls, config: SelectionConfig, beta: float) -> SelectionParams:
        """Params from the selection settings and the arena's ``beta`` (``ArenaConfig.beta``).

        Raises:
            ValueError: an unknown constraint name.
        """
        get_constraint(config.constraint)
        return cls(
            constraint=config.constraint,
            weights=PriorityWeights.from_config(config),
            beta=jnp.float32(beta),
            risk=RiskParams(measure=config.risk, kappa=jnp.float32(config.kappa)),
        )


@flax.struct.dataclass
class Selection:
    """The chosen candidate.

    Attributes:
        index: () buffer slot of the chosen candidate.
        fallback: () no candidate passed the constraint; the safest one was taken.
        score: () prioritisation score of the chosen candidate (``-inf`` on fallback).
        end_pose: (3,) its predicted world end pose (the members' mean).
        end_epsilon: () its epsilon as the risk measure judges it (at ``end_pose`` for ``mean``).
        num_safe: () how many buffer candidates passed the constraint.
    """

    index: Array
    fallback: Array
    score: Array
    end_pose: Array
    end_epsilon: Array
    num_safe: Array


@jax.jit
def select(robot_pose: Array, candidates: CandidateView, arena: Arena, params: SelectionParams) -> Selection:
    """Choose the next behaviour to execute from the candidate buffer.

    Args:
        robot_pose: (3,) current world pose (x, y, yaw); meant to be inside the safe region.
        candidates: the buffer, C slots.
        arena: the safe region.
        params: constraint, weights, beta and the risk measure.
    """
    end_pose = compose_pose(robot_pose, candidates.local_end_pose)
    s, s_next = robot_pose[:2], end_pose[:, :2]
    eps_s = epsilon(arena, s, params.beta)
    eps_next = epsilon(arena, s_next, params.beta)
    grad_s = epsilon_gradient(arena, s, params.beta)
    constraint = get_constraint(params.constraint)
    if params.risk.measure == MEAN:
        safe = constraint(s, s_next, eps_s, eps_next, grad_s)
    else:
        member_xy = compose_pose(robot_pose, candidates.member_local_end_pose)[..., :2]  # (C, E, 2)
        var = candidates.member_position_var

        def eps_at(xy: Array) -> Array:
            return epsilon(arena, xy, params.beta)

        eps_next = judged(eps_at, member_xy, var, params.risk)
        if constraint.margin is None:
            safe = jnp.ones(eps_next.shape, bool)
        else:
            margin = constraint.margin

            def margin_at(xy: Array) -> Array:
                return margin(s, xy[None], eps_s, eps_at(xy)[None], grad_s)[0]

            safe = constraint.passes(judged(margin_at, member_xy, var, params.risk))
    safe = safe & candidates.mask
    scores = score(safe, eps_next, candidates.disagreement, candidates.novelty, params.weights)
    any_safe = jnp.any(safe)
    safest = jnp.argmax(jnp.where(candidates.mask, eps_next, -jnp.inf))
    index = jnp.where(any_safe, jnp.argmax(scores), safest)
    return Selection(
        index=index,
        fallback=~any_safe,
        score=scores[index],
        end_pose=end_pose[index],
        end_epsilon=eps_next[index],
        num_safe=jnp.sum(safe),
    )


@jax.jit
def remove(mask: Array, index: Array) -> Array:
    """The buffer mask (C,) with slot ``index`` () emptied."""
    return mask.at[index].set(False)
