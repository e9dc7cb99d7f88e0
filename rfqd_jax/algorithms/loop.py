"""The sequential reset-free loop (paper Algorithm 1) and its baselines.

One real evaluation per :meth:`Runner.step`, in plain Python calling jitted pieces:

* ``rf_qd``: candidates from QD in imagination, behaviour selection policy (safety
  constraint + prioritisation) while epsilon(s) > 0 (farther than ``arena.beta`` from the
  unsafe set), recovery policy over the real archive otherwise, and after any behaviour that
  collided (the robot's body touched the unsafe set). ``beta`` is the robot's margin: the
  signed distance is measured from the torso centre, while legs reach ~0.28 m. When no candidate passes the constraint (the paper is silent),
  ``selection.fallback`` decides: ``safest`` executes the candidate of highest predicted
  epsilon, ``recovery`` runs the recovery policy instead; both are counted as fallbacks.
  With ``selection.refill_on_fallback`` a step whose buffer has no passing candidate first
  refills the buffer by imagination (the paper refills only an empty one) and selects again;
  if imagination finds nothing new, the old buffer and its choice stand;
* ``da_qd``: a uniformly random imagined candidate, emulated resets (circle: 0.5 m outside;
  room: on any collision);
* ``naive_da_qd``: DA-QD never reset;
* ``vanilla_qd``: Iso+LineDD offspring of the real archive executed directly, no model.

Every algorithm's robot is also reset when it fell in ``loop.fall_reset_after`` behaviours in
a row (it is lying down; :mod:`rfqd_jax.algorithms.resets`).

Every algorithm starts with ``loop.random_init`` uniformly random genotypes; RF-QD's
recovery policy guards this phase too, as soon as the real archive holds an entry (the
paper's Algorithm 1 initialises before its loop and is silent on safety there; unguarded, one
seed in ten of our Table 1 runs walked out past the reset margin in its first 100 gaits). Every
executed behaviour (recovery ones too) enters the replay buffer; only valid ones (no
collision, fall or NaN) that were not recovery moves can enter the real archive. Keys are
``fold_in(seed key, evaluation index)``, so a run resumed from a checkpoint draws exactly
what the uninterrupted run would have.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax import arenas
from rfqd_jax.algorithms.candidates import (
    CandidateBuffer,
    candidates_from_imagination,
    choose,
    empty_candidates,
    rescored,
    take,
)
from rfqd_jax.algorithms.counters import Counters
from rfqd_jax.algorithms.imagined_qd import ImaginationSetup, imagined_repertoire, predict
from rfqd_jax.algorithms.resets import needs_reset, reset_rule, stays_down
from rfqd_jax.config import Config, ConfigError
from rfqd_jax.controller import NUM_PARAMS
from rfqd_jax.model.replay_buffer import ReplayBuffer, add_trajectory, init_buffer
from rfqd_jax.model.model_state import ModelState, init_model_state
from rfqd_jax.model.training import train
from rfqd_jax.qd.map_elites import ask
from rfqd_jax.qd.metrics import archive_stats
from rfqd_jax.qd.repertoire import AddStatus, Repertoire, add, is_filled, repertoire_from_config
from rfqd_jax.seed_axis import stack_trees, take_seed, tree_where
from rfqd_jax.selection.policy import Selection, SelectionParams
from rfqd_jax.selection.recovery import recover
from rfqd_jax.sharding import first_device, leading_sharding, mesh_from_config, replicate
from rfqd_jax.state import STATE_DIM
from rfqd_jax.torso_path import encode_path
from rfqd_jax.types import Array, PRNGKey
from rfqd_jax.world import World, make_world
from rfqd_jax.world.base import BehaviourResult

MODEL_BASED = ("rf_qd", "da_qd", "naive_da_qd")


@flax.struct.dataclass
class LoopArrays:
    """Device state of a run: everything numeric that a checkpoint must hold.

    Attributes:
        key: the run's root key; step keys are ``fold_in(key, evaluation)``.
        real: the real repertoire (extras: ``disagreement`` (C,), ``local_end_pose`` (C, 3)).
        candidates: the candidate buffer.
        model_state: ensemble weights, optimiser and normalisers.
        buffer: replay buffer of every executed behaviour.
        start_state_sum: (46,) sum of observed gait-start states (imagination starts from the mean).
        start_state_count: () how many were summed.
        last_collided: () the last executed behaviour touched an obstacle: the robot's body is
            in the unsafe set, so RF-QD recovers next.
        recovery_collided: () that behaviour was a recovery move and collided: with
            ``selection.escape_contact`` RF-QD takes a random gait next instead.
    """

    key: PRNGKey
    real: Repertoire
    candidates: CandidateBuffer
    model_state: ModelState
    buffer: ReplayBuffer
    start_state_sum: Array
    start_state_count: Array
    last_collided: Array
    recovery_collided: Array

    @property
    def start_state(self) -> Array:
        """(46,) mean gait-start state seen so far."""
        return self.start_state_sum / jnp.maximum(self.start_state_count, 1)


@flax.struct.dataclass
class Ledger:
    """The fields of :class:`LoopArrays` that an executed behaviour changes (meanings as there).

    The jitted bookkeeping takes and returns these alone: every leaf of a jitted call's arguments
    and outputs costs dispatch time, and the key, candidates and model state would add ~40 leaves.
    """

    real: Repertoire
    buffer: ReplayBuffer
    start_state_sum: Array
    start_state_count: Array
    last_collided: Array
    recovery_collided: Array

    @classmethod
    def of(cls, arrays: LoopArrays) -> Ledger:
        """The ledger's fields of ``arrays``."""
        return cls(**{f.name: getattr(arrays, f.name) for f in dataclasses.fields(cls)})

    def into(self, arrays: LoopArrays) -> LoopArrays:
        """``arrays`` with the ledger's fields replaced."""
        return arrays.replace(**{f.name: getattr(self, f.name) for f in dataclasses.fields(self)})


def init_arrays(config: Config) -> LoopArrays:
    """Empty archive, buffers and a freshly initialised model for ``config``."""
    key, init_key = jax.random.split(jax.random.key(config.seed))
    extras = {"disagreement": jnp.zeros(()), "local_end_pose": jnp.zeros((3,))}
    real = repertoire_from_config(config.repertoire, NUM_PARAMS, config.task.descriptor_bound, config.seed, extras)
    return LoopArrays(
        key=key,
        real=real,
        candidates=empty_candidates(config.imagination.candidate_capacity, NUM_PARAMS),
        model_state=init_model_state(init_key, config.model),
        buffer=init_buffer(config.model.replay_capacity, config.model.model_step),
        start_state_sum=jnp.zeros((STATE_DIM,), jnp.float32),
        start_state_count=jnp.zeros((), jnp.int32),
        last_collided=jnp.zeros((), bool),
        recovery_collided=jnp.zeros((), bool),
    )


def step_keys(key: PRNGKey, evaluation: Array) -> PRNGKey:
    """The (4,) keys of one step (choice, refill, retraining, spare): ``split(fold_in(key, evaluation), 4)``."""
    return jax.random.split(jax.random.fold_in(key, evaluation), 4)


@jax.jit
def _step_keys(key: PRNGKey, evaluation: Array) -> tuple[PRNGKey, ...]:
    """:func:`step_keys` as four keys in one dispatch (op by op it was three programs a step)."""
    return tuple(step_keys(key, evaluation))


@jax.jit
def _uniform_slot(key: PRNGKey, mask: Array) -> Array:
    """A uniformly random index among the True slots of ``mask`` (K,)."""
    return jax.random.categorical(key, jnp.where(mask, 0.0, -jnp.inf))


def _record_start_state(total: Array, count: Array, result: BehaviourResult) -> tuple[Array, Array]:
    """Add the gait-start state (46,) of an execution to the running ``total`` (46,) and ``count`` () (finite ones only)."""
    start = result.trajectory.states[0]
    finite = jnp.all(jnp.isfinite(start))
    return total + jnp.where(finite, start, 0.0), count + finite.astype(jnp.int32)


@jax.jit
def _selection_inputs(
    arena: arenas.Arena, pose: Array, last_collided: Array, recovery_collided: Array, mask: Array, real: Repertoire
) -> dict[str, Array]:
    """What ``Runner._choose`` branches on, for one host read instead of five.

    The signed distance () of the pose (3,) to the unsafe set, the last collision flags ()
    (any behaviour, a recovery move), whether the candidate mask (K,) holds any candidate (),
    and whether the real archive holds an entry (), without which there is nothing to recover
    with. The batched runner vmaps it.
    """
    distance = arenas.signed_distance(arena, pose[:2])
    return {
        "distance": distance, "collided": last_collided, "recovery_collided": recovery_collided,
        "any_candidate": jnp.any(mask), "any_entry": jnp.any(is_filled(real)),
    }


def random_genotype(key: PRNGKey) -> Array:
    """A uniformly random genotype (36,): the random initialisation's gaits and the escape gaits."""
    return jax.random.uniform(key, (NUM_PARAMS,))


@jax.jit
def _recovery_genotype(pose: Array, real: Repertoire, arena: arenas.Arena) -> Array:
    """Genotype (36,) of the real-archive entry that :func:`recover` picks from ``pose`` (3,).

    One dispatch: the first recovery of a run, often thousands of evaluations in, compiles
    one function instead of seven op-by-op pieces. The batched runner vmaps the same function.
    """
    return real.genotypes[recover(pose, real.extras["local_end_pose"], is_filled(real), arena).index]


def _add_to_archive(
    real: Repertoire, params: Array, result: BehaviourResult, disagreement: Array, archivable: Array
) -> tuple[Repertoire, Array]:
    """Offer the executed genotype (36,) to the real archive; returns it and the () AddStatus.

    ``archivable`` () False (a recovery move) masks the entry invalid: :func:`add` then reports
    NOT_ADDED and leaves every cell as it was.
    """
    extras = {"disagreement": disagreement[None], "local_end_pose": result.local_end_pose[None]}
    valid = (result.valid & archivable)[None]
    real, status = add(real, params[None], result.descriptor[None], result.fitness[None], extras, valid)
    return real, status[0]


def _archive_summary(real: Repertoire) -> dict[str, Array]:
    """The archive's () ``qd_score``, ``coverage``, ``num_filled`` and ``max_fitness`` for the log."""
    stats = archive_stats(real)
    return {"qd_score": stats.qd_score, "coverage": stats.coverage, "num_filled": stats.num_filled, "max_fitness": stats.max_fitness}


def record(
    ledger: Ledger,
    params: Array,
    result: BehaviourResult,
    disagreement: Array,
    archivable: Array,
    arena: arenas.Arena,
    model_step: int,
) -> tuple[Ledger, dict[str, Array]]:
    """One run's bookkeeping of an executed genotype ``params`` (36,), traced in both runners' jits.

    Updates the start-state sum, the replay buffer, the collision flags and (if ``archivable`` ()
    bool, traced: a recovery move is not) the real archive. The archive summary is left to the
    caller: the batched runner computes it seed by seed (a vmapped sum over the cells rounds
    differently).

    Returns:
        The ledger and the log row's device values: ``status`` () AddStatus, ``end_distance`` ()
        (signed distance of the end pose to the unsafe set), ``end_pose`` (3,), ``start_pose``
        (3,), ``path`` (P, 2) (the torso's way, :attr:`BehaviourResult.path`), ``descriptor`` (2,),
        and () ``fitness``, ``valid``, ``collided``, ``fell``, ``nan``, ``disagreement``.
    """
    total, count = _record_start_state(ledger.start_state_sum, ledger.start_state_count, result)
    real, status = _add_to_archive(ledger.real, params, result, disagreement, archivable)
    ledger = Ledger(
        real=real,
        buffer=add_trajectory(ledger.buffer, result.trajectory, model_step),
        start_state_sum=total,
        start_state_count=count,
        last_collided=result.collided,
        recovery_collided=result.collided & ~archivable,
    )
    out = {
        # a diverged behaviour ends nowhere (NaN): neither outside nor a reason to reset
        "status": status, "end_distance": jnp.where(result.nan, jnp.nan, arenas.signed_distance(arena, result.end_pose[:2])),
        "end_pose": result.end_pose, "start_pose": result.start_pose, "path": result.path, "descriptor": result.descriptor,
        "fitness": result.fitness, "valid": result.valid, "collided": result.collided, "fell": result.fell,
        "nan": result.nan, "disagreement": disagreement,
    }
    return ledger, out


@partial(jax.jit, static_argnames="model_step", donate_argnums=0)
def _record(
    ledger: Ledger,
    params: Array,
    result: BehaviourResult,
    disagreement: Array,
    archivable: Array,
    arena: arenas.Arena,
    candidate_mask: Array,
    model_step: int,
) -> tuple[Ledger, dict[str, Array]]:
    """:func:`record`, the archive summary and the () count of ``candidate_mask`` (K,) (what the
    step left in the candidate buffer) in one dispatch, for one host read of the outputs.

    ``ledger`` is donated: the replay buffer and the archive are updated in place, not copied.
    """
    ledger, out = record(ledger, params, result, disagreement, archivable, arena, model_step)
    return ledger, {**out, **_archive_summary(ledger.real), "candidates": jnp.sum(candidate_mask)}


def rescore(arrays: LoopArrays, setup: ImaginationSetup) -> CandidateBuffer:
    """The candidate buffer re-predicted by the (retrained) model; an empty buffer is kept as is.

    Computed at every retraining, empty buffer or not: one program compiled at the first
    retraining, no host read, where a branch on emptiness compiled it at the first retraining
    that met a non-empty buffer (thousands of evaluations in, on the GPU). The batched runner
    vmaps it.
    """
    cand = arrays.candidates
    new = rescored(cand, predict(arrays.model_state, cand.params, arrays.start_state, setup))
    return tree_where(jnp.any(cand.mask), new, cand)


_rescore = jax.jit(rescore, static_argnames="setup")


def count_outcome(counters: Counters, out: dict[str, np.ndarray], reset: bool, fall_reset_after: int) -> bool:
    """Add one run's evaluation outcome (host copy of :func:`record`'s outputs) to its ``counters``.

    ``reset``: the algorithm's reset rule fired. A robot that has now fallen ``fall_reset_after``
    (> 0) times in a row is reset too (:func:`~rfqd_jax.algorithms.resets.stays_down`). Returns
    whether the robot is reset.
    """
    fell = bool(out["fell"])
    counters.falls += int(fell)
    counters.falls_in_a_row = counters.falls_in_a_row + 1 if fell else 0
    fallen = stays_down(counters.falls_in_a_row, fall_reset_after)
    reset = reset or fallen
    counters.fall_resets += int(fallen)
    if reset:  # the robot stands at the start again
        counters.falls_in_a_row = 0
    counters.evaluations += 1
    counters.added_new += int(out["status"] == AddStatus.NEW)
    counters.added_improved += int(out["status"] == AddStatus.IMPROVED)
    counters.collisions += int(out["collided"])
    counters.discarded_nan += int(out["nan"])
    counters.invalid += int(~out["valid"])
    counters.steps_outside += int(out["end_distance"] <= 0.0)
    counters.resets += int(reset)
    return reset


NO_SELECTION = -1
"""The ``passing`` output of an evaluation whose behaviour the selection policy did not choose."""


def log_row(mode: str, out: dict[str, np.ndarray], reset: bool, counters: Counters) -> dict[str, Any]:
    """The log row of one run's evaluation from the host copy of :func:`_record`'s outputs and the counters.

    ``out["passing"]`` (optional): how many buffer candidates passed the safety constraint when
    the selection policy chose this evaluation's behaviour, :data:`NO_SELECTION` (or absent)
    when it did not; logged as ``passing_candidates`` (empty when it did not).
    """
    status = AddStatus(int(out["status"])).name.lower()
    row: dict[str, Any] = {"evaluation": counters.evaluations, "mode": mode, "status": status}
    row.update(dict(zip(("x", "y", "yaw"), out["end_pose"].tolist())))
    row.update(dict(zip(("start_x", "start_y"), out["start_pose"][:2].tolist())))
    row.update(dict(zip(("descriptor_x", "descriptor_y"), out["descriptor"].tolist())))
    row.update(
        fitness=float(out["fitness"]), valid=bool(out["valid"]), collided=bool(out["collided"]),
        fell=bool(out["fell"]), end_distance=float(out["end_distance"]), reset=reset, disagreement=float(out["disagreement"]),
    )
    # The summary's keys in sorted order, as the values of a jitted dict come back.
    row.update({k: float(out[k]) for k in ("coverage", "max_fitness", "num_filled", "qd_score")})
    row["candidates"] = int(out["candidates"])
    passing = int(out.get("passing", NO_SELECTION))
    row["passing_candidates"] = passing if passing != NO_SELECTION else None
    row.update(counters.as_dict())
    row["path"] = encode_path(out["path"])
    return row


class Runner:
    """Holds a run's world, arena and state, and executes one real evaluation per step."""

    def __init__(self, config: Config, world: World | None = None) -> None:
        if config.parallel.distributed:
            raise ConfigError("parallel.distributed: one run does not span hosts (BatchedRunner's seeds do); allowed: false")
        self.config = config
        self.mesh = mesh_from_config(config.parallel)
        self.placement = first_device()
        self.arena = self.place(arenas.build_arena(config.arena, config.seed))
        self.world = world if world is not None else make_world(config, columns=arenas.columns(self.arena))
        self.setup = ImaginationSetup.from_config(config, None if self.mesh is None else leading_sharding(self.mesh))
        self.selection = SelectionParams.from_config(config.selection, config.arena.beta)
        self.reset_rule = reset_rule(config.loop.algorithm, config.arena.kind)
        self.arrays = self.place(init_arrays(config))
        self._not_imagined = self.place(jnp.zeros(()))  # the disagreement logged for moves not imagined
        self.counters = Counters()
        self.last_train_report: Any = None
        self.last_selection: Selection | None = None  # the policy's choice in this step, if it chose

    @property
    def evaluation(self) -> int:
        """Evaluations executed so far."""
        return self.counters.evaluations

    @property
    def done(self) -> bool:
        """The evaluation budget is spent."""
        return self.evaluation >= self.config.loop.budget

    def place(self, tree: Any) -> Any:
        """``tree`` committed to the run's device, the first of the mesh if there is one.

        The run's own arrays are placed so (at the start and on resume): jit compiles again for
        an argument that is merely uncommitted (fresh arrays, restored ones), and an MJX world's
        outputs are committed to that device. The C world's outputs stay uncommitted host
        arrays that jit moves as it needs. Only the imagination runs on the mesh (:meth:`_refill`).
        """
        return jax.device_put(tree, self.placement)

    def _keys(self) -> tuple[PRNGKey, ...]:
        return _step_keys(self.arrays.key, self.evaluation)

    def _retrain(self, key: PRNGKey) -> None:
        self.arrays = self.arrays.replace(model_state=self._train(key))
        self.counters.retrains += 1
        self.arrays = self.arrays.replace(candidates=_rescore(self.arrays, self.setup))

    def _train(self, key: PRNGKey) -> ModelState:
        """The run's model trained as the one seed of a batch of S = 1."""
        arrays = stack_trees([self.arrays.model_state]), stack_trees([self.arrays.buffer]), key[None]
        model_state, (self.last_train_report,) = train(*arrays, self.config.model)
        return take_seed(model_state, 0)

    def _refill(self, key: PRNGKey) -> None:
        """New candidates by imagination; on a mesh its inputs are copied to every device for the
        split batch, and the imagined archive is gathered back to the run's device."""
        inputs = (key, self.arrays.real, self.arrays.model_state, self.arrays.start_state)
        if self.mesh is not None:
            inputs = replicate(inputs, self.mesh)
        imagined, _, generations = imagined_repertoire(*inputs, self.setup)
        cand = candidates_from_imagination(self.place(imagined), self.arrays.real, self.config.imagination.candidate_capacity)
        self.arrays = self.arrays.replace(candidates=cand)
        self.counters.refills += 1
        self.counters.imagined_generations += int(generations)

    def _recovery(self, pose: Array) -> tuple[Array, Array, str, bool]:
        """Greedy recovery over the real archive: the entry projected to end safest."""
        self.counters.recovery_steps += 1
        return _recovery_genotype(pose, self.arrays.real, self.arena), self._not_imagined, "recovery", False

    def _escape(self, key: PRNGKey) -> tuple[Array, Array, str, bool]:
        """A random gait (36,) after a recovery move that collided (``selection.escape_contact``);
        a recovery step, archived if valid."""
        self.counters.recovery_steps += 1
        return random_genotype(key), self._not_imagined, "escape", True

    def _random(self, key: PRNGKey) -> tuple[Array, Array, str, bool]:
        """A uniformly random genotype (36,): the random initialisation."""
        return random_genotype(key), self._not_imagined, "random", True

    def _select(self, pose: Array, cand: CandidateBuffer) -> tuple[Selection, CandidateBuffer, Array, Array]:
        """The selection policy over ``cand``: its choice, the buffer without it, genotype (36,), disagreement ().

        The choice is kept in ``last_selection`` for the step's log row (``passing_candidates``).
        """
        chosen, *rest = choose(pose, cand, self.arrays.real, self.arena, self.selection, self.config.repertoire.novelty_k)
        self.last_selection = chosen
        return chosen, *rest

    def _choose(self, pose: Array, keys: tuple[PRNGKey, ...]) -> tuple[Array, Array, str, bool]:
        """Genotype (36,), its predicted disagreement, the mode, and whether it may be archived."""
        cfg = self.config
        algorithm = cfg.loop.algorithm
        initialising = self.evaluation < cfg.loop.random_init
        if initialising and algorithm != "rf_qd":
            return self._random(keys[0])
        if algorithm == "vanilla_qd":
            return ask(keys[0], self.arrays.real, cfg.variation)[0], self._not_imagined, "variation", True
        a = self.arrays
        now = jax.device_get(
            _selection_inputs(self.arena, pose, a.last_collided, a.recovery_collided, a.candidates.mask, a.real)
        )
        unsafe = not float(now["distance"]) > cfg.arena.beta or bool(now["collided"])
        if algorithm == "rf_qd" and unsafe and bool(now["any_entry"]):
            if cfg.selection.escape_contact and bool(now["recovery_collided"]):
                return self._escape(keys[0])
            return self._recovery(pose)
        if initialising:
            return self._random(keys[0])
        any_candidate = bool(now["any_candidate"])
        refilled = not any_candidate
        if refilled:
            self._refill(keys[1])
            any_candidate = bool(jnp.any(self.arrays.candidates.mask))
        cand = self.arrays.candidates
        if not any_candidate:
            self.counters.empty_imagination += 1
            return ask(keys[0], self.arrays.real, cfg.variation)[0], self._not_imagined, "variation", True
        if algorithm == "rf_qd":
            chosen, cand, params, disagreement = self._select(pose, cand)
            if bool(chosen.fallback) and cfg.selection.refill_on_fallback and not refilled:
                kept = self.arrays.candidates
                self._refill(keys[1])  # keys[1] refills an empty buffer, which this step did not
                self.counters.fallback_refills += 1
                if bool(jnp.any(self.arrays.candidates.mask)):
                    chosen, cand, params, disagreement = self._select(pose, self.arrays.candidates)
                else:  # imagination found nothing new: the old buffer and its choice stand
                    self.arrays = self.arrays.replace(candidates=kept)
            if bool(chosen.fallback):
                self.counters.fallbacks += 1
                if cfg.selection.fallback == "recovery":
                    return self._recovery(pose)
        else:
            cand, params, disagreement = take(cand, _uniform_slot(keys[0], cand.mask))
        self.arrays = self.arrays.replace(candidates=cand)
        return params, disagreement, "candidate", True

    def step(self) -> dict[str, Any]:
        """Execute one behaviour in the world and update everything; returns the log row."""
        cfg = self.config
        keys = self._keys()
        pose = self.world.pose
        self.last_selection = None
        params, disagreement, mode, archivable = self._choose(pose, keys)
        result = self.world.execute(params)
        ledger, out = _record(
            Ledger.of(self.arrays), params, result, disagreement, archivable, self.arena, self.arrays.candidates.mask,
            cfg.model.model_step,
        )
        self.arrays = ledger.into(self.arrays)
        if self.last_selection is not None:
            out = {**out, "passing": self.last_selection.num_safe}
        out = jax.device_get(out)  # one host read of every scalar the counters and the row need
        reset = needs_reset(self.reset_rule, float(out["end_distance"]), cfg.arena.reset_margin, bool(out["collided"]))
        c = self.counters
        reset = count_outcome(c, out, reset, cfg.loop.fall_reset_after)
        if reset:
            self.world.reset()
        if cfg.loop.algorithm in MODEL_BASED and c.evaluations >= cfg.loop.random_init:
            since = c.evaluations - cfg.loop.random_init
            if since % cfg.loop.retrain_every == 0:
                self._retrain(keys[2])
        return log_row(mode, out, reset, c)
