"""Replications as a batch axis: the S seeds of one configuration stepped together.

:class:`BatchedRunner` holds S independent runs of :class:`~rfqd_jax.algorithms.loop.Runner`
in one process. Their device state is the sequential loop's :class:`LoopArrays` stacked on
a leading seed axis; every numeric step is the sequential loop's own jitted function,
vmapped over that axis. One :meth:`BatchedRunner.step` executes one real evaluation for
EVERY seed and returns S log rows (the sequential row plus ``seed``).

All seeds share the evaluation index, so everything the sequential loop decides from the
index alone happens in step: the random-init phase, the retraining evaluations. What
depends on a seed's own state is decided per seed with masks, never with a Python branch:

* selection: RF-QD's recovery policy (taken within ``arena.beta`` of the unsafe set or after
  a collision), the selection policy, the variation offspring (empty imagination) and DA-QD's
  uniform pick are all computed for every seed, and ``jnp.where`` on the seed's mode picks one;
* refill: when ANY seed needs a refill (it is in the candidate branch with an empty
  buffer, or with ``selection.refill_on_fallback`` no passing candidate), QD in imagination
  runs vmapped for ALL seeds with their own keys and only the seeds that needed it take the
  new buffer; the others keep theirs. The vmapped ``while_loop`` runs until the slowest seed
  is done, each seed's carry frozen once its own condition fails, so a seed's imagined
  repertoire is the one it would get alone;
* retraining: :func:`~rfqd_jax.model.training.train` trains the S models, each with its
  own early stopping (a stopped seed keeps its best weights while the others go on), the
  seeds' epochs mapped as ``model.seed_mapping`` says;
* resets: only the seeds whose reset rule fires, or whose robot stays down
  (``loop.fall_reset_after``), are put back (C backend: that world's ``reset``; MJX: that
  seed's data replaced by its reset data).

Worlds: :mod:`rfqd_jax.world.seed_worlds` (MuJoCo C or MJX, one robot per seed); training:
:mod:`rfqd_jax.model.training`; pytree helpers: :mod:`rfqd_jax.seed_axis`.

Equivalence (MuJoCo C backend, ``tests/algorithms/test_replications.py``): seed ``s`` of a
batched run is ``Runner(replace(config, seed=s))``. Vanilla-QD rows are equal bit for bit.
With the default ``model.seed_mapping: map`` a seed's trained weights are those of its run
alone bit for bit, and on the CPU every seed of a batch of four took its run alone's
decisions with the same predicted disagreement over 200 evaluations (DA-QD, naive DA-QD,
RF-QD; ``python -m tests.fixtures.record_decisions --agreement 200``). With ``vmap`` XLA
rounds the batched Adam update differently from the unbatched one in the last bit, Adam's
normalised steps carry those bits up, and a long run can take another, equally valid, path
than the sequential run of the same seed once a decision lies within that rounding.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax import arenas
from rfqd_jax.algorithms.candidates import CandidateBuffer, candidates_from_imagination, select_and_take, take
from rfqd_jax.algorithms.counters import Counters
from rfqd_jax.algorithms.imagined_qd import ImaginationSetup, imagined_repertoire
from rfqd_jax.algorithms.loop import (
    MODEL_BASED,
    NO_SELECTION,
    Ledger,
    LoopArrays,
    _archive_summary,
    _recovery_genotype,
    _selection_inputs,
    _uniform_slot,
    count_outcome,
    init_arrays,
    log_row,
    random_genotype,
    record,
    rescore,
    step_keys,
)
from rfqd_jax.algorithms.resets import needs_reset, reset_rule
from rfqd_jax.config import Config, VariationConfig
from rfqd_jax.model.training import TrainReport, train
from rfqd_jax.qd.map_elites import ask
from rfqd_jax.qd.repertoire import Repertoire
from rfqd_jax.seed_axis import stack_trees, tree_where, where_seeds
from rfqd_jax.selection.policy import SelectionParams
from rfqd_jax.sharding import check_divisible, initialize_distributed, mesh_from_config, process_seeds, shard_leading
from rfqd_jax.types import Array, PRNGKey
from rfqd_jax.world.base import BehaviourResult
from rfqd_jax.world.seed_worlds import make_seed_worlds

MODES = ("random", "variation", "recovery", "candidate", "escape")
"""Row ``mode`` names, indexed by the integer modes of :class:`Choice`."""
RANDOM, VARIATION, RECOVERY, CANDIDATE, ESCAPE = range(len(MODES))

_seed_selection_inputs = jax.jit(jax.vmap(_selection_inputs))
"""``loop._selection_inputs`` per seed: (S,) distances, both collision flags, any-candidate and any-entry flags."""


# --------------------------------------------------------------------------- the loop, vmapped


@flax.struct.dataclass
class Choice:
    """What every seed executes at this evaluation.

    Attributes:
        params: (S, 36) genotypes.
        disagreement: (S,) predicted disagreement of the chosen candidates (0 otherwise).
        mode: (S,) int32 index into :data:`MODES`.
        fallback: (S,) no candidate passed the safety constraint (RF-QD).
        passing: (S,) int32 candidates that passed the constraint where the selection policy
            chose, ``loop.NO_SELECTION`` elsewhere.
    """

    params: Array
    disagreement: Array
    mode: Array
    fallback: Array
    passing: Array


def _uniform_choice(params: Array, mode: int) -> Choice:
    """Every seed in ``mode`` with genotypes ``params`` (S, 36)."""
    num = params.shape[0]
    return Choice(
        params, jnp.zeros((num,)), jnp.full((num,), mode, jnp.int32), jnp.zeros((num,), bool),
        jnp.full((num,), NO_SELECTION, jnp.int32),
    )


@jax.jit
def _step_keys(keys: PRNGKey, evaluation: Array) -> PRNGKey:
    """(S, 4) step keys: :func:`~rfqd_jax.algorithms.loop.step_keys` per seed, as ``Runner._keys``."""
    return jax.vmap(step_keys, in_axes=(0, None))(keys, evaluation)


@jax.jit
def _random_choice(keys: PRNGKey) -> Choice:
    """Uniformly random genotypes from the (S,) keys (random-init phase)."""
    return _uniform_choice(jax.vmap(random_genotype)(keys), RANDOM)


@jax.jit
def _init_choice(
    keys: PRNGKey, real: Repertoire, poses: Array, arena: arenas.Arena, recovering: Array, escaping: Array
) -> Choice:
    """Random-init phase: random genotypes, recovery for the (S,) ``recovering`` seeds (RF-QD);
    the (S,) ``escaping`` ones take their random genotype as an escape."""
    random = _random_choice(keys)
    recovery = jax.vmap(_recovery_genotype)(poses, real, arena)
    return random.replace(
        params=jnp.where(recovering[:, None], recovery, random.params),
        mode=jnp.where(recovering, RECOVERY, jnp.where(escaping, ESCAPE, RANDOM)).astype(jnp.int32),
    )


@partial(jax.jit, static_argnames="variation")
def _variation_choice(keys: PRNGKey, arrays: LoopArrays, variation: VariationConfig) -> Choice:
    """One Iso+LineDD offspring of each seed's real archive (Vanilla-QD)."""
    return _uniform_choice(jax.vmap(lambda k, r: ask(k, r, variation)[0])(keys, arrays.real), VARIATION)


@partial(jax.jit, static_argnames=("setup", "capacity"))
def _refill(
    keys: PRNGKey, arrays: LoopArrays, needed: Array, setup: ImaginationSetup, capacity: int
) -> tuple[CandidateBuffer, Array]:
    """QD in imagination for every seed; only the ``needed`` (S,) seeds take the new buffer.

    Returns:
        The candidate buffers and the (S,) imagined generations (0 where not needed).
    """

    def one(key: PRNGKey, a: LoopArrays) -> tuple[CandidateBuffer, Array]:
        imagined, _, generations = imagined_repertoire(key, a.real, a.model_state, a.start_state, setup)
        return candidates_from_imagination(imagined, a.real, capacity), generations

    candidates, generations = jax.vmap(one)(keys, arrays)
    return where_seeds(needed, candidates, arrays.candidates), jnp.where(needed, generations, 0)


@partial(jax.jit, static_argnames=("algorithm", "recovery_fallback", "novelty_k", "variation"))
def _candidate_choice(
    keys: PRNGKey,
    arrays: LoopArrays,
    poses: Array,
    arena: arenas.Arena,
    selection: SelectionParams,
    recovering: Array,
    escaping: Array,
    algorithm: str,
    recovery_fallback: bool,
    novelty_k: int,
    variation: VariationConfig,
) -> tuple[Choice, CandidateBuffer]:
    """``Runner._choose`` after a refill, for every seed; each option computed, one kept per seed.

    The (S,) ``recovering`` seeds take the recovery policy's genotype, the ``escaping`` ones a
    random gait (``Runner._escape``, from the same key).

    Returns:
        The choice and the candidate buffers with the executed candidates removed.
    """

    def one(
        key: PRNGKey, a: LoopArrays, pose: Array, ar: arenas.Arena, rec: Array, esc: Array
    ) -> tuple[Choice, CandidateBuffer]:
        real, cand = a.real, a.candidates
        has_candidates = jnp.any(cand.mask)
        offspring = ask(key, real, variation)[0]
        recovery = _recovery_genotype(pose, real, ar)
        escape = random_genotype(key)
        if algorithm == "rf_qd":
            chosen, remaining, params, disagreement = select_and_take(pose, cand, real, ar, selection, novelty_k)
            fallback = chosen.fallback & has_candidates & ~rec & ~esc
            passing = jnp.where(has_candidates & ~rec & ~esc, chosen.num_safe, NO_SELECTION)
        else:
            remaining, params, disagreement = take(cand, _uniform_slot(key, cand.mask))
            fallback = jnp.zeros((), bool)
            passing = jnp.asarray(NO_SELECTION)
        to_recovery = rec | (fallback & recovery_fallback)
        execute_candidate = has_candidates & ~to_recovery & ~esc
        other = jnp.where(esc, escape, jnp.where(to_recovery, recovery, offspring))
        mode = jnp.where(to_recovery, RECOVERY, jnp.where(has_candidates, CANDIDATE, VARIATION))
        choice = Choice(
            params=jnp.where(execute_candidate, params, other),
            disagreement=jnp.where(execute_candidate, disagreement, 0.0),
            mode=jnp.where(esc, ESCAPE, mode).astype(jnp.int32),
            fallback=fallback,
            passing=passing.astype(jnp.int32),
        )
        return choice, tree_where(execute_candidate, remaining, cand)

    return jax.vmap(one)(keys, arrays, poses, arena, recovering, escaping)


@partial(jax.jit, static_argnames="model_step", donate_argnums=0)
def _record(
    ledger: Ledger, choice: Choice, result: BehaviourResult, arena: arenas.Arena, candidate_mask: Array, model_step: int
) -> tuple[Ledger, dict[str, Array]]:
    """``loop.record`` per seed (recovery moves not archivable), each seed's archive summary and
    the count of its ``candidate_mask`` row (S, K): what the step left in its candidate buffer.

    ``ledger`` is donated: the replay buffers and archives are updated in place, not copied.

    Returns:
        The ledgers and ``loop._record``'s outputs, with a leading seed axis S.
    """

    def one(book: Ledger, c: Choice, r: BehaviourResult, ar: arenas.Arena) -> tuple[Ledger, dict[str, Array]]:
        return record(book, c.params, r, c.disagreement, c.mode != RECOVERY, ar, model_step)

    ledger, out = jax.vmap(one)(ledger, choice, result, arena)
    # Seed by seed: a vmapped sum over the cells rounds differently from the sequential one.
    summary = jax.lax.map(_archive_summary, ledger.real)
    return ledger, {**out, **summary, "candidates": jnp.sum(candidate_mask, axis=1)}


@partial(jax.jit, static_argnames="setup")
def _rescore(arrays: LoopArrays, setup: ImaginationSetup) -> CandidateBuffer:
    """``loop.rescore`` per seed: each non-empty candidate buffer re-predicted by its seed's retrained model."""
    return jax.vmap(lambda a: rescore(a, setup))(arrays)


def _seed_out(out: dict[str, np.ndarray], s: int) -> dict[str, np.ndarray]:
    """Seed ``s``'s share of a step's host outputs, without the seed axis (as ``Runner`` has them)."""
    return {k: v[s] for k, v in out.items()}


class BatchedRunner:
    """S seeds of one config in one process; one real evaluation per seed per :meth:`step`.

    Seed ``s`` behaves as ``Runner(replace(config, seed=s))`` (see the module docstring for
    how exactly).

    With ``config.parallel.devices`` other than 1 every array with a seed axis (loop arrays,
    arenas, MJX data) is split over a 1-D mesh of devices (:mod:`rfqd_jax.sharding`) and the
    jitted steps run partitioned; S must be a multiple of the device count. With
    ``parallel.distributed`` the process joins a ``jax.distributed`` job and keeps its
    contiguous share of ``seeds``.

    Attributes:
        config: the shared config (its ``seed`` is ignored).
        seeds: the S seeds (this process's share), in row order.
        mesh: the devices the seed axis is split over (None: the default device).
        arena: the S arenas stacked (seeded column layouts).
        world: the S robots.
        arrays: the S runs' :class:`LoopArrays` stacked on a leading seed axis.
        counters: one :class:`Counters` per seed.
        last_train_reports: one report per seed of the last retraining.
    """

    def __init__(self, config: Config, seeds: list[int]) -> None:
        if not seeds or len(set(seeds)) != len(seeds):
            raise ValueError(f"seeds must be a non-empty list of distinct seeds, got {seeds}")
        initialize_distributed(config.parallel)
        seeds = process_seeds(seeds)
        self.mesh = mesh_from_config(config.parallel)
        if self.mesh is not None:
            check_divisible(len(seeds), self.mesh, "seeds")
        configs = [replace(config, seed=s) for s in seeds]
        seed_arenas = [arenas.build_arena(c.arena, c.seed) for c in configs]
        self.config = config
        self.seeds = seeds
        self.arena = stack_trees(seed_arenas)
        self.world = make_seed_worlds(config, seed_arenas, self.mesh)
        self.setup = ImaginationSetup.from_config(config)
        self.selection = SelectionParams.from_config(config.selection, config.arena.beta)
        self.reset_rule = reset_rule(config.loop.algorithm, config.arena.kind)
        self.arrays = stack_trees([init_arrays(c) for c in configs])
        self.arena, self.arrays = self.place((self.arena, self.arrays))
        self.counters = [Counters() for _ in seeds]
        self.last_train_reports: list[TrainReport] = []

    def place(self, tree: Any) -> Any:
        """``tree`` (leading seed axis) split over the mesh, or left as it is on one device."""
        return tree if self.mesh is None else shard_leading(tree, self.mesh)

    @property
    def evaluation(self) -> int:
        """Evaluations executed so far (the same for every seed)."""
        return self.counters[0].evaluations

    @property
    def done(self) -> bool:
        """The evaluation budget is spent."""
        return self.evaluation >= self.config.loop.budget

    def _choose(self, poses: Array, keys: PRNGKey) -> Choice:
        """Every seed's behaviour; refills the seeds' buffers that need it and counts refills."""
        cfg = self.config
        initialising = self.evaluation < cfg.loop.random_init
        if initialising and cfg.loop.algorithm != "rf_qd":
            return _random_choice(keys[:, 0])
        if cfg.loop.algorithm == "vanilla_qd":
            return _variation_choice(keys[:, 0], self.arrays, cfg.variation)
        a = self.arrays
        now = jax.device_get(
            _seed_selection_inputs(self.arena, poses, a.last_collided, a.recovery_collided, a.candidates.mask, a.real)
        )
        # Runner._choose's rule, on the same (float64) numbers: recover within beta of the unsafe
        # set, or after a collision, once the archive holds an entry; escape after a recovery
        # move that collided.
        outside = ~(now["distance"].astype(np.float64) > cfg.arena.beta)
        unsafe = (outside | now["collided"]) & now["any_entry"] & (cfg.loop.algorithm == "rf_qd")
        escaping = unsafe & now["recovery_collided"] & cfg.selection.escape_contact
        recovering = unsafe & ~escaping
        if initialising:
            return _init_choice(keys[:, 0], a.real, poses, self.arena, recovering, escaping)
        needed = ~unsafe & ~now["any_candidate"]
        if needed.any():
            self.arrays = self.arrays.replace(candidates=self._refill_seeds(keys[:, 1], needed))
        choice, candidates = self._choice(keys[:, 0], poses, recovering, escaping)
        if cfg.selection.refill_on_fallback:
            # Runner._choose's second chance, per seed: a seed with no passing candidate that
            # did not refill this step refills and selects again, unless imagination found nothing
            again = np.asarray(choice.fallback) & ~needed
            if again.any():
                kept = self.arrays.candidates
                refilled = self._refill_seeds(keys[:, 1], again)
                for c, fell_back in zip(self.counters, again):
                    c.fallback_refills += int(fell_back)
                retry = again & np.asarray(jnp.any(refilled.mask, axis=-1))
                self.arrays = self.arrays.replace(candidates=where_seeds(retry, refilled, kept))
                second, second_candidates = self._choice(keys[:, 0], poses, recovering, escaping)
                choice = where_seeds(retry, second, choice)
                candidates = where_seeds(retry, second_candidates, candidates)
        self.arrays = self.arrays.replace(candidates=candidates)
        return choice

    def _refill_seeds(self, keys: PRNGKey, needed: np.ndarray) -> CandidateBuffer:
        """The candidate buffers with the ``needed`` (S,) seeds' refilled by imagination; counts them."""
        candidates, generations = _refill(keys, self.arrays, needed, self.setup, self.config.imagination.candidate_capacity)
        for c, refilled, gens in zip(self.counters, needed, np.asarray(generations)):
            c.refills += int(refilled)
            c.imagined_generations += int(gens)
        return candidates

    def _choice(
        self, keys: PRNGKey, poses: Array, recovering: np.ndarray, escaping: np.ndarray
    ) -> tuple[Choice, CandidateBuffer]:
        """:func:`_candidate_choice` over the current buffers."""
        cfg = self.config
        return _candidate_choice(
            keys, self.arrays, poses, self.arena, self.selection, recovering, escaping,
            algorithm=cfg.loop.algorithm,
            recovery_fallback=cfg.selection.fallback == "recovery",
            novelty_k=cfg.repertoire.novelty_k,
            variation=cfg.variation,
        )

    def _retrain(self, keys: PRNGKey) -> None:
        arrays = self.arrays
        model_state, self.last_train_reports = train(arrays.model_state, arrays.buffer, keys, self.config.model, mesh=self.mesh)
        self.arrays = self.arrays.replace(model_state=model_state)
        self.arrays = self.arrays.replace(candidates=_rescore(self.arrays, self.setup))
        for c in self.counters:
            c.retrains += 1

    def _count(self, out: dict[str, np.ndarray]) -> np.ndarray:
        """Update every seed's counters from the step's host outputs; returns the (S,) reset mask."""
        cfg = self.config
        end_distance = out["end_distance"].astype(np.float64)
        reset = np.broadcast_to(
            needs_reset(self.reset_rule, end_distance, cfg.arena.reset_margin, out["collided"]), end_distance.shape
        ).copy()  # writable: a seed whose robot stays down is reset too
        model_based = cfg.loop.algorithm in MODEL_BASED
        for s, c in enumerate(self.counters):
            reset[s] = count_outcome(c, _seed_out(out, s), bool(reset[s]), cfg.loop.fall_reset_after)
            c.recovery_steps += int(out["mode"][s] in (RECOVERY, ESCAPE))
            c.fallbacks += int(out["fallback"][s])
            c.empty_imagination += int(model_based and out["mode"][s] == VARIATION)
        return reset

    def _row(self, s: int, out: dict[str, np.ndarray], reset: bool) -> dict[str, Any]:
        """Seed ``s``'s log row, ``Runner.step``'s row after ``seed``."""
        row = log_row(MODES[int(out["mode"][s])], _seed_out(out, s), reset, self.counters[s])
        return {"seed": self.seeds[s], **row}

    def step(self) -> list[dict[str, Any]]:
        """Execute one behaviour per seed and update everything; returns the S log rows."""
        cfg = self.config
        keys = _step_keys(self.arrays.key, self.evaluation)
        choice = self._choose(self.world.poses(), keys)
        result = self.world.execute(choice.params)
        ledger, recorded = _record(
            Ledger.of(self.arrays), choice, result, self.arena, self.arrays.candidates.mask, cfg.model.model_step
        )
        self.arrays = ledger.into(self.arrays)
        out = jax.device_get({**recorded, "mode": choice.mode, "fallback": choice.fallback, "passing": choice.passing})
        reset = self._count(out)
        if reset.any():
            self.world.reset(reset)
        since = self.evaluation - cfg.loop.random_init
        if cfg.loop.algorithm in MODEL_BASED and since >= 0 and since % cfg.loop.retrain_every == 0:
            self._retrain(keys[:, 2])
        return [self._row(s, out, bool(reset[s])) for s in range(len(self.seeds))]
