"""One step of the reset-free loop (paper Algorithm 1) for ONE run: pure functions, vmapped over seeds.

An evaluation of a run is: :func:`plan` (is the robot in danger? does the candidate buffer
need a refill?), :func:`refill` (QD in imagination, only for the runs that need it),
:func:`choose` (the behaviour to execute), the world, then :func:`record` (archive, replay
buffer, counters, the reset rule). Each takes and returns one run's state
(:class:`~rfqd_jax.algorithms.run_state.RunState`) with no Python branch on its values; the
runner (:mod:`rfqd_jax.algorithms.runner`) calls them through the jitted functions of
:mod:`rfqd_jax.algorithms.seed_step`, which map them over the leading seed axis of S runs. What the algorithm is
(:mod:`rfqd_jax.algorithms.variants`) is static: it decides which options are traced at all.

How a run chooses, in order (``initialising``: fewer than ``loop.random_init`` evaluations):

1. ``escape``: an algorithm that recovers, in danger (within ``arena.beta`` of the unsafe set,
   or its last behaviour collided, and the real archive holds an entry) right after a
   recovery move that collided (``selection.escape_contact``): a random gait;
2. ``recovery``: in danger otherwise: the recovery policy's entry of the real archive; also
   RF-QD's choice when no candidate passes the constraint and ``selection.fallback`` is
   ``recovery``;
3. ``random``: initialising: a uniformly random genotype;
4. ``variation``: Vanilla-QD, or a model-based run whose imagination found no candidate: an
   Iso+LineDD offspring of the real archive;
5. ``candidate``: the selection policy's (RF-QD) or a uniformly random (DA-QD) candidate.

All random draws of a step come from one key (choice) and a second (refill), so a run decides
the same whatever runs beside it.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from rfqd_jax import arenas
from rfqd_jax.algorithms.candidates import (
    CandidateBuffer,
    candidates_from_imagination,
    predicted_ends,
    rescored,
    select_and_take,
    take,
    with_members,
)
from rfqd_jax.algorithms.imagined_qd import imagined_repertoire, predict
from rfqd_jax.algorithms.resets import needs_reset, stays_down
from rfqd_jax.algorithms.run_state import RunState
from rfqd_jax.algorithms.step_setup import StepSetup
from rfqd_jax.algorithms.variants import Choosing
from rfqd_jax.controller import NUM_PARAMS
from rfqd_jax.model.replay_buffer import add_trajectory
from rfqd_jax.model.model_state import ModelState
from rfqd_jax.qd.map_elites import ask
from rfqd_jax.qd.repertoire import AddStatus, Repertoire, add, is_filled
from rfqd_jax.seed_axis import tree_where
from rfqd_jax.selection.policy import SelectionParams
from rfqd_jax.selection.recovery import recover
from rfqd_jax.state import compose_pose
from rfqd_jax.types import Array, PRNGKey
from rfqd_jax.world.base import BehaviourResult

MODES = ("random", "variation", "recovery", "candidate", "escape")
"""Log-row ``mode`` names, indexed by :attr:`Choice.mode`."""
RANDOM, VARIATION, RECOVERY, CANDIDATE, ESCAPE = range(len(MODES))
NO_SELECTION = -1
""":attr:`Choice.passing` of a behaviour the selection policy did not choose."""


@flax.struct.dataclass
class Plan:
    """What a run's state says before it chooses (each () bool)."""

    recovering: Array
    escaping: Array
    needs_refill: Array


@flax.struct.dataclass
class Choice:
    """What a run executes at this evaluation.

    Attributes:
        params: (36,) genotype.
        disagreement: () predicted disagreement of the chosen candidate (0 otherwise).
        mode: () int32 index into :data:`MODES`.
        fallback: () no candidate passed the safety constraint (RF-QD).
        passing: () int32 candidates that passed the constraint where the selection policy
            chose, :data:`NO_SELECTION` elsewhere.
        predicted_end_pose: (3,) the executed candidate's predicted world end pose from the pose
            it was chosen at (the members' mean); NaN where no candidate is executed.
        predicted_worst_end_pose: (3,) that of the member ending closest to the unsafe set.
        predicted_local_end_pose: (3,) the mean's end pose in the behaviour's start frame.
    """

    params: Array
    disagreement: Array
    mode: Array
    fallback: Array
    passing: Array
    predicted_end_pose: Array
    predicted_worst_end_pose: Array
    predicted_local_end_pose: Array


def random_genotype(key: PRNGKey) -> Array:
    """A uniformly random genotype (36,): the random initialisation's gaits and the escape gaits."""
    return jax.random.uniform(key, (NUM_PARAMS,))


def recovery_genotype(pose: Array, real: Repertoire, arena: arenas.Arena) -> Array:
    """Genotype (36,) of the real-archive entry that :func:`~rfqd_jax.selection.recovery.recover` picks from ``pose`` (3,)."""
    return real.genotypes[recover(pose, real.extras["local_end_pose"], is_filled(real), arena).index]


def uniform_slot(key: PRNGKey, mask: Array) -> Array:
    """() a uniformly random index among the True slots of ``mask`` (K,)."""
    return jax.random.categorical(key, jnp.where(mask, 0.0, -jnp.inf))


def plan(state: RunState, pose: Array, arena: arenas.Arena, initialising: Array, setup: StepSetup) -> Plan:
    """Is the robot at ``pose`` (3,) in danger, and does the buffer need a refill before :func:`choose`?"""
    chosen = setup.algorithm
    if chosen.recovers:
        near = ~(arenas.signed_distance(arena, pose[:2]) > setup.beta_above)
        danger = (near | state.last_collided) & jnp.any(is_filled(state.real))
    else:
        danger = jnp.zeros((), bool)
    escaping = danger & state.recovery_collided & setup.escape_contact
    empty = ~jnp.any(state.candidates.mask)
    return Plan(recovering=danger & ~escaping, escaping=escaping, needs_refill=chosen.uses_model & ~initialising & ~danger & empty)


def refill(key: PRNGKey, state: RunState, needed: Array, setup: StepSetup, fallback: Array) -> RunState:
    """QD in imagination if ``needed`` (); the run's state with the new candidates.

    ``fallback`` (): a second-chance refill of a buffer with no passing candidate
    (``selection.refill_on_fallback``): the new buffer is taken only if imagination found a
    candidate (else the old one and its choice stand), and it counts in ``fallback_refills``.
    Traced, so that both refills are one program: the first fallback of a run compiles nothing.
    """
    imagined, _, generations = imagined_repertoire(key, state.real, state.model_state, state.start_state, setup.imagination)
    new = candidates_from_imagination(imagined, state.real, setup.capacity)
    new = with_members(new, predict(state.model_state, new.params, state.start_state, setup.imagination, with_variance=True))
    took = needed & (jnp.any(new.mask) | ~fallback)
    counters = state.counters.add(
        refills=needed, imagined_generations=jnp.where(needed, generations, 0), fallback_refills=needed & fallback
    )
    return state.replace(candidates=tree_where(took, new, state.candidates), counters=counters)


def choose(
    key: PRNGKey,
    state: RunState,
    pose: Array,
    arena: arenas.Arena,
    selection: SelectionParams,
    plan_: Plan,
    initialising: Array,
    setup: StepSetup,
) -> tuple[Choice, CandidateBuffer]:
    """The behaviour to execute (the module docstring's order) and the buffer without it."""
    chosen, real, cand = setup.algorithm, state.real, state.candidates
    random = random_genotype(key)
    offspring = ask(key, real, setup.variation)[0]
    rec, esc = plan_.recovering, plan_.escaping
    no_selection = jnp.asarray(NO_SELECTION, jnp.int32)
    slot = jnp.zeros((), jnp.int32)
    if chosen.chooses is Choosing.VARIATION:
        has = jnp.zeros((), bool)
        fallback, passing = has, no_selection
        remaining, params, disagreement = cand, offspring, jnp.zeros(())
    elif chosen.chooses is Choosing.SELECTION:
        has = jnp.any(cand.mask)
        selected, remaining, params, disagreement = select_and_take(pose, cand, real, arena, selection, setup.novelty_k)
        selecting = has & ~rec & ~esc & ~initialising
        fallback = selected.fallback & selecting
        passing = jnp.where(selecting, selected.num_safe, no_selection)
        slot = selected.index
    else:
        has = jnp.any(cand.mask)
        slot = uniform_slot(key, cand.mask)
        remaining, params, disagreement = take(cand, slot)
        fallback, passing = jnp.zeros((), bool), no_selection
    to_recovery = rec | (fallback & setup.recovery_fallback)
    execute_candidate = has & ~to_recovery & ~esc & ~initialising
    recovery = recovery_genotype(pose, real, arena) if chosen.recovers else random
    other = jnp.where(esc, random, jnp.where(to_recovery, recovery, jnp.where(initialising, random, offspring)))
    mode = jnp.where(initialising, RANDOM, jnp.where(has, CANDIDATE, VARIATION))
    mode = jnp.where(esc, ESCAPE, jnp.where(to_recovery, RECOVERY, mode))
    predicted = jax.tree.map(lambda p: jnp.where(execute_candidate, p, jnp.nan), predicted_ends(pose, cand, slot, arena))
    choice = Choice(
        params=jnp.where(execute_candidate, params, other),
        disagreement=jnp.where(execute_candidate, disagreement, 0.0),
        mode=mode.astype(jnp.int32),
        fallback=fallback,
        passing=passing.astype(jnp.int32),
        predicted_end_pose=predicted[0],
        predicted_worst_end_pose=predicted[1],
        predicted_local_end_pose=predicted[2],
    )
    return choice, tree_where(execute_candidate, remaining, cand)


def record(
    state: RunState, choice: Choice, result: BehaviourResult, arena: arenas.Arena, setup: StepSetup
) -> tuple[RunState, dict[str, Array]]:
    """Account the executed ``choice`` and its ``result``: archive, replay buffer, flags, counters, reset.

    Every executed behaviour enters the replay buffer and the start-state mean (finite starts);
    only valid ones that were not recovery moves are offered to the real archive.

    Returns:
        The state and the row's device values: ``status`` () AddStatus, ``end_distance`` ()
        (signed distance of the end pose to the unsafe set; NaN for a diverged behaviour),
        ``reset`` () (the emulated human puts the robot back now), ``end_pose`` (3,),
        ``start_pose`` (3,), ``path`` (P, 2), ``descriptor`` (2,) and () ``fitness``, ``valid``,
        ``collided``, ``fell``, ``nan``, ``disagreement``, ``mode``, ``passing``, ``fallback``, and
        the executed candidate's predictions (:func:`predicted_columns` of ``predicted``,
        ``predicted_worst`` and ``predicted_settled``: the mean composed at the measured gait start).
    """
    archivable = choice.mode != RECOVERY
    start = result.trajectory.states[0]
    finite = jnp.all(jnp.isfinite(start))
    extras = {"disagreement": choice.disagreement[None], "local_end_pose": result.local_end_pose[None]}
    real, status = add(
        state.real, choice.params[None], result.descriptor[None], result.fitness[None], extras, (result.valid & archivable)[None]
    )
    status = status[0]
    end_distance = jnp.where(result.nan, jnp.nan, arenas.signed_distance(arena, result.end_pose[:2]))
    c = state.counters
    falls_in_a_row = jnp.where(result.fell, c.falls_in_a_row + 1, 0)
    fallen = stays_down(falls_in_a_row, setup.fall_reset_after)
    reset = needs_reset(setup.reset_rule, end_distance, setup.reset_margin, result.collided) | fallen
    counters = c.replace(falls_in_a_row=jnp.where(reset, 0, falls_in_a_row)).add(
        evaluations=1, resets=reset, steps_outside=end_distance <= 0.0,
        recovery_steps=(choice.mode == RECOVERY) | (choice.mode == ESCAPE), collisions=result.collided,
        fallbacks=choice.fallback, discarded_nan=result.nan, invalid=~result.valid,
        added_new=status == AddStatus.NEW, added_improved=status == AddStatus.IMPROVED,
        empty_imagination=setup.algorithm.uses_model & (choice.mode == VARIATION), falls=result.fell, fall_resets=fallen,
    )
    state = state.replace(
        real=real,
        buffer=add_trajectory(state.buffer, result.trajectory, setup.model_step),
        start_state_sum=state.start_state_sum + jnp.where(finite, start, 0.0),
        start_state_count=state.start_state_count + finite.astype(jnp.int32),
        last_collided=result.collided,
        recovery_collided=result.collided & ~archivable,
        counters=counters,
    )
    settled = compose_pose(result.start_pose, choice.predicted_local_end_pose)
    out = {
        "status": status, "end_distance": end_distance, "reset": reset, "end_pose": result.end_pose,
        "start_pose": result.start_pose, "path": result.path, "descriptor": result.descriptor,
        "fitness": result.fitness, "valid": result.valid, "collided": result.collided, "fell": result.fell,
        "nan": result.nan, "disagreement": choice.disagreement, "mode": choice.mode, "passing": choice.passing,
        "fallback": choice.fallback,
        **predicted_columns("predicted", choice.predicted_end_pose, arena),
        **predicted_columns("predicted_worst", choice.predicted_worst_end_pose, arena),
        **predicted_columns("predicted_settled", settled, arena),
    }
    return state, out


def predicted_columns(name: str, pose: Array, arena: arenas.Arena) -> dict[str, Array]:
    """A predicted end pose's row values: ``{name}_x``, ``{name}_y`` and ``{name}_end_distance`` (signed, m)."""
    return {f"{name}_x": pose[0], f"{name}_y": pose[1], f"{name}_end_distance": arenas.signed_distance(arena, pose[:2])}


def rescore(state: RunState, model_state: ModelState, setup: StepSetup) -> RunState:
    """The state with a retrained ``model_state``, one more retraining counted, its candidates re-predicted.

    An empty buffer is kept as it is; the prediction runs either way (one program, no host read).
    """
    cand = state.candidates
    new = rescored(cand, predict(model_state, cand.params, state.start_state, setup.imagination, with_variance=True))
    return state.replace(
        model_state=model_state, candidates=tree_where(jnp.any(cand.mask), new, cand), counters=state.counters.add(retrains=1)
    )
