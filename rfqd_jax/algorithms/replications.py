"""Replications as a batch axis: the S seeds of one configuration stepped together.

:class:`BatchedRunner` holds S independent runs of :class:`~rfqd_jax.algorithms.loop.Runner`
in one process. Their device state is the sequential loop's :class:`LoopArrays` stacked on
a leading seed axis; every numeric step is the sequential loop's own jitted function,
vmapped over that axis. One :meth:`BatchedRunner.step` executes one real evaluation for
EVERY seed and returns S log rows (the sequential row plus ``seed``).

All seeds share the evaluation index, so everything the sequential loop decides from the
index alone happens in step: the random-init phase, the retraining evaluations. What
depends on a seed's own state is decided per seed with masks, never with a Python branch:

* selection: RF-QD's recovery policy (taken within ``arena.beta`` of the unsafe set), the
  selection policy, the variation offspring (empty imagination) and DA-QD's uniform pick are
  all computed for every seed, and ``jnp.where`` on the seed's mode picks one;
* refill: when ANY seed needs a refill (it is in the candidate branch with an empty
  buffer), QD in imagination runs vmapped for ALL seeds with their own keys and only the
  seeds that needed it take the new buffer; the others keep theirs. The vmapped
  ``while_loop`` runs until the slowest seed is done, each seed's carry frozen once its own
  condition fails, so a seed's imagined repertoire is the one it would get alone;
* retraining: :func:`train_seeds` runs ``training.train``'s early stopping per seed on
  vmapped epochs; a stopped seed keeps its best weights while the others go on;
* resets: only the seeds whose reset rule fires are put back (C backend: that world's
  ``reset``; MJX: that seed's data replaced by its reset data).

Worlds (``config.world.backend``): ``mjx`` executes the S behaviours as one vmapped call of
:func:`~rfqd_jax.world.mjx_world.execute_behaviour` from per-seed ``mjx.Data`` (the point
on an accelerator); ``mujoco`` holds S :class:`MujocoWorld` and loops over them in Python
(the faster one on a CPU). Each seed has its own arena (column layouts are seeded), hence
its own scene.

Equivalence (MuJoCo C backend, ``tests/algorithms/test_replications.py``): seed ``s`` of a
batched run is ``Runner(replace(config, seed=s))``. Vanilla-QD rows are equal bit for bit.
For the model-based algorithms every decision, every executed genotype and every world
outcome matched over the tested run, but the model's weights are not bit-equal: XLA rounds
the vmapped Adam update differently from the unbatched one in the last bit, and Adam's
normalised steps carry those bits up (predicted disagreement within 1e-3 relative after four
retrainings). A long run can therefore take another, equally valid, path than the
sequential run of the same seed once a decision lies within that rounding.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, Protocol, TypeVar

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from rfqd_jax import arenas
from rfqd_jax.algorithms.candidates import CandidateBuffer, candidates_from_imagination, rescored, take
from rfqd_jax.algorithms.counters import Counters
from rfqd_jax.algorithms.imagined_qd import ImaginationSetup, imagined_repertoire, predict
from rfqd_jax.algorithms.loop import (
    MODEL_BASED,
    LoopArrays,
    _add_to_archive,
    _archive_summary,
    _record_start_state,
    _uniform_slot,
    init_arrays,
)
from rfqd_jax.algorithms.resets import needs_reset, reset_rule
from rfqd_jax.config import Config, ControllerConfig, ModelConfig, VariationConfig, WorldConfig
from rfqd_jax.controller import NUM_PARAMS
from rfqd_jax.model.replay_buffer import ReplayBuffer, add_trajectory, holdout_mask, input_dim, train_mask
from rfqd_jax.model.training import ModelState, TrainReport, evaluate, fit_normalizers, split_counts, train_epoch
from rfqd_jax.qd.map_elites import ask
from rfqd_jax.qd.repertoire import AddStatus, is_filled, novelty
from rfqd_jax.selection.policy import CandidateView, SelectionParams, select
from rfqd_jax.selection.recovery import recover
from rfqd_jax.state import pose_from_qpos
from rfqd_jax.types import Array, PRNGKey
from rfqd_jax.world.base import BehaviourResult
from rfqd_jax.world.mjx_world import _MjxBackend, execute_behaviour
from rfqd_jax.world.mujoco_world import MujocoWorld
from rfqd_jax.world.scene import Scene, build_scene
from rfqd_jax.world.timing import BehaviourTiming

MODES = ("random", "variation", "recovery", "candidate")
"""Row ``mode`` names, indexed by the integer modes of :class:`Choice`."""
RANDOM, VARIATION, RECOVERY, CANDIDATE = range(len(MODES))

Tree = TypeVar("Tree")


def stack_trees(trees: list[Tree]) -> Tree:
    """Stack equally shaped pytrees on a new leading (seed) axis."""
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *trees)


def _tree_where(cond: Array, new: Tree, old: Tree) -> Tree:
    """``new`` if ``cond`` () else ``old``, leaf by leaf."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(cond, a, b), new, old)


where_seeds = jax.jit(jax.vmap(_tree_where))
"""Per seed, ``new`` where ``mask`` (S,) else ``old``: ``where_seeds(mask, new, old)`` on trees of leading axis S."""

_poses = jax.jit(pose_from_qpos)
_signed_distances = jax.jit(jax.vmap(arenas.signed_distance))
"""(S,) signed distances of (S, 2) points, each in its seed's arena; the same floats as ``Runner``'s."""


# --------------------------------------------------------------------------- worlds


class SeedWorlds(Protocol):
    """S robots, one per seed, each in its own scene."""

    def poses(self) -> Array:
        """(S, 3) world poses of the torsos."""
        ...

    def execute(self, params: Array) -> BehaviourResult:
        """Run the behaviour ``params[s]`` (S, 36) on robot s from where it stands; results (S, ...)."""
        ...

    def reset(self, mask: np.ndarray) -> None:
        """Put the robots where ``mask`` (S,) is True back at their initial pose."""
        ...


class MujocoSeedWorlds:
    """S MuJoCo C worlds stepped one after the other in Python."""

    def __init__(self, scenes: list[Scene], world: WorldConfig, controller: ControllerConfig) -> None:
        self.worlds = [MujocoWorld(scene, world, controller) for scene in scenes]

    def poses(self) -> Array:
        """(S, 3) world poses of the torsos."""
        return jnp.stack([w.pose for w in self.worlds])

    def execute(self, params: Array) -> BehaviourResult:
        """Each world runs its row of ``params`` (S, 36); results stacked (S, ...)."""
        return stack_trees([w.execute(p) for w, p in zip(self.worlds, params)])

    def reset(self, mask: np.ndarray) -> None:
        """Reset the worlds where ``mask`` (S,) is True."""
        for world, chosen in zip(self.worlds, mask):
            if chosen:
                world.reset()


def _stack_models(models: list[mjx.Model]) -> tuple[mjx.Model, Any]:
    """One model whose leaves that differ between seeds get a leading seed axis.

    Returns:
        The model and its ``vmap`` in_axes (0 on the stacked leaves, None elsewhere). With
        one shared scene nothing is stacked and the vmapped behaviour is exactly
        ``MjxBatchWorld.execute_batch``.
    """
    flat = [jax.tree_util.tree_flatten(m) for m in models]
    treedef = flat[0][1]
    if any(t != treedef for _, t in flat):
        raise ValueError("the seeds' scenes differ in structure (not only in column positions)")
    leaves, axes = [], []
    for per_seed in zip(*(f for f, _ in flat)):
        shared = all(np.array_equal(np.asarray(per_seed[0]), np.asarray(x)) for x in per_seed[1:])
        leaves.append(per_seed[0] if shared else jnp.stack(per_seed))
        axes.append(None if shared else 0)
    return jax.tree_util.tree_unflatten(treedef, leaves), jax.tree_util.tree_unflatten(treedef, axes)


class MjxSeedWorlds:
    """S robots on MJX, one vmapped behaviour call for all; each seed's data and scene its own.

    Seeds whose arenas differ (seeded column layouts) differ only in geom positions, so
    those leaves of the model carry the seed axis and the rest is shared.
    """

    def __init__(self, scenes: list[Scene], world: WorldConfig, controller: ControllerConfig) -> None:
        obstacles = scenes[0].obstacle_geoms
        if any(not np.array_equal(s.obstacle_geoms, obstacles) for s in scenes):
            raise ValueError("the seeds' scenes have different obstacle geoms")
        backends = [_MjxBackend(scene, world, controller) for scene in scenes]
        self._model, model_axes = _stack_models([b.model for b in backends])
        self._reset_data = stack_trees([b.reset_data() for b in backends])
        self.data = self._reset_data
        behaviour = partial(
            execute_behaviour,
            obstacles=obstacles,
            timing=BehaviourTiming.from_config(world),
            world=world,
            controller=controller,
        )
        self._execute = jax.jit(jax.vmap(behaviour, in_axes=(model_axes, 0, 0)))

    def poses(self) -> Array:
        """(S, 3) world poses of the torsos."""
        return _poses(self.data.qpos)

    def execute(self, params: Array) -> BehaviourResult:
        """One vmapped behaviour per seed from its current data; ``params`` (S, 36)."""
        self.data, result = self._execute(self._model, self.data, jnp.asarray(params, jnp.float32))
        return result

    def reset(self, mask: np.ndarray) -> None:
        """Replace the data of the seeds where ``mask`` (S,) is True by their reset data."""
        self.data = where_seeds(jnp.asarray(mask), self._reset_data, self.data)


def make_seed_worlds(config: Config, seed_arenas: list[arenas.Arena]) -> SeedWorlds:
    """The worlds of ``config.world.backend``, one scene per seed's arena."""
    scenes = [build_scene(config.world, config.arena, arenas.columns(a)) for a in seed_arenas]
    if config.world.backend == "mjx":
        return MjxSeedWorlds(scenes, config.world, config.controller)
    return MujocoSeedWorlds(scenes, config.world, config.controller)


# --------------------------------------------------------------------------- training


@dataclass
class _EarlyStopping:
    """``training.train``'s stopping rule for S seeds at once (host side, float64 like Python floats).

    Attributes:
        best_loss: (S,) lowest stopping-set MSE so far.
        best_epoch: (S,) epoch of ``best_loss`` (0 = before training).
        stale: (S,) epochs in a row without a significant gain.
        epochs: (S,) epochs the seed has run.
        active: (S,) the seed is still training.
    """

    best_loss: np.ndarray
    best_epoch: np.ndarray
    stale: np.ndarray
    epochs: np.ndarray
    active: np.ndarray

    @classmethod
    def start(cls, initial_loss: np.ndarray) -> _EarlyStopping:
        """State before the first epoch, from the (S,) initial stopping-set MSE."""
        zeros = np.zeros(initial_loss.shape, np.int64)
        return cls(initial_loss.copy(), zeros, zeros.copy(), zeros.copy(), np.ones(initial_loss.shape, bool))

    def update(self, epoch: int, loss: np.ndarray, config: ModelConfig) -> np.ndarray:
        """Account epoch ``epoch`` of stopping-set MSE ``loss`` (S,); returns the (S,) seeds whose best it is."""
        significant = self.best_loss - loss > config.min_improvement * np.abs(self.best_loss)
        improved = self.active & (loss < self.best_loss)
        self.best_loss = np.where(improved, loss, self.best_loss)
        self.best_epoch = np.where(improved, epoch, self.best_epoch)
        self.stale = np.where(self.active, np.where(significant, 0, self.stale + 1), self.stale)
        self.epochs = np.where(self.active, epoch, self.epochs)
        self.active = self.active & (self.stale < config.patience)
        return improved


@partial(jax.jit, static_argnames=("fraction", "std_floor"))
def _prepare(
    model_state: ModelState, buffer: ReplayBuffer, fraction: float, std_floor: float
) -> tuple[ModelState, Array, Array, Array]:
    """Per seed: refit normalisers, count the split, pick the stopping set.

    Returns:
        The model states, (S,) training and (S,) hold-out counts, and the (S, capacity)
        stopping-set masks (hold-out, or training where the hold-out set is empty).
    """

    def one(state: ModelState, buf: ReplayBuffer) -> tuple[ModelState, Array, Array, Array]:
        num_train, num_holdout = split_counts(buf, fraction)
        mask = jnp.where(num_holdout > 0, holdout_mask(buf, fraction), train_mask(buf, fraction))
        return fit_normalizers(state, buf, std_floor), num_train, num_holdout, mask

    return jax.vmap(one)(model_state, buffer)


@partial(jax.jit, static_argnames="config")
def _evaluate_seeds(
    model_state: ModelState, buffer: ReplayBuffer, mask: Array, config: ModelConfig
) -> dict[str, Array]:
    """:func:`~rfqd_jax.model.training.evaluate` per seed; each metric (S,)."""
    return jax.vmap(lambda m, b, k: evaluate(m, b, k, config))(model_state, buffer, mask)


@partial(jax.jit, static_argnames=("config", "bound_penalty_weight"))
def _epoch_seeds(
    model_state: ModelState, buffer: ReplayBuffer, keys: PRNGKey, config: ModelConfig, bound_penalty_weight: float
) -> tuple[PRNGKey, ModelState, dict[str, Array]]:
    """Split each seed's key (S,) like ``train`` does, then one :func:`train_epoch` per seed."""
    keys, subs = jax.vmap(jax.random.split, out_axes=1)(keys)
    epoch = jax.vmap(lambda m, b, k: train_epoch(m, b, k, config, bound_penalty_weight))
    model_state, metrics = epoch(model_state, buffer, subs)
    return keys, model_state, metrics


def _f64(values: Array) -> np.ndarray:
    """(S,) device values as float64 on the host, the Python floats ``train`` compares."""
    return np.asarray(jax.device_get(values), np.float64)


def train_seeds(
    model_state: ModelState,
    buffer: ReplayBuffer,
    keys: PRNGKey,
    config: ModelConfig,
    std_floor: float = 1e-6,
    bound_penalty_weight: float = 0.01,
) -> tuple[ModelState, list[TrainReport]]:
    """:func:`~rfqd_jax.model.training.train` for S seeds at once, its semantics per seed.

    Every seed's normalisers are refit, then vmapped epochs run until every seed has met
    the early-stopping rule (``config.patience`` epochs without a relative gain of
    ``config.min_improvement``) or ``config.max_epochs``. A seed that has stopped keeps
    the weights of its best epoch (possibly epoch 0) while the others go on.

    Args:
        model_state: S model states (leading seed axis).
        buffer: S replay buffers.
        keys: (S,) training keys.
        config: the model config shared by the seeds.
        std_floor: normaliser floor, as in ``train``.
        bound_penalty_weight: log-std bound penalty, as in ``train``.

    Returns:
        The S best model states and one report per seed (``seconds`` is the shared wall time).

    Raises:
        ValueError: a seed's buffer holds no training transition, or the buffers hold
            transitions of another model step.
    """
    if buffer.inputs.shape[-1] != input_dim(config.model_step):
        width = buffer.inputs.shape[-1]
        raise ValueError(f"the buffers hold inputs of width {width}, not of model step {config.model_step}")
    start = time.perf_counter()
    model_state, num_train, num_holdout, mask = _prepare(model_state, buffer, config.holdout_fraction, std_floor)
    num_train, num_holdout = np.asarray(num_train), np.asarray(num_holdout)
    if np.any(num_train == 0):
        raise ValueError(f"the replay buffer of seed index {int(np.argmin(num_train))} holds no training transition")
    metrics = jax.device_get(_evaluate_seeds(model_state, buffer, mask, config))
    mse, nll, train_nll = [_f64(metrics["mse"])], [_f64(metrics["nll"])], []
    stopping = _EarlyStopping.start(mse[0])
    best_state = model_state
    for epoch in range(1, config.max_epochs + 1):
        keys, model_state, epoch_metrics = _epoch_seeds(model_state, buffer, keys, config, bound_penalty_weight)
        metrics = jax.device_get(_evaluate_seeds(model_state, buffer, mask, config))
        mse.append(_f64(metrics["mse"]))
        nll.append(_f64(metrics["nll"]))
        train_nll.append(_f64(epoch_metrics["train_nll"]))
        improved = stopping.update(epoch, mse[-1], config)
        if improved.any():
            best_state = where_seeds(jnp.asarray(improved), model_state, best_state)
        if not stopping.active.any():
            break
    seconds = time.perf_counter() - start
    reports = [
        TrainReport(
            epochs=int(stopping.epochs[s]),
            best_epoch=int(stopping.best_epoch[s]),
            num_train=int(num_train[s]),
            num_holdout=int(num_holdout[s]),
            stopping_set="holdout" if num_holdout[s] > 0 else "train",
            initial_loss=float(mse[0][s]),
            best_loss=float(stopping.best_loss[s]),
            holdout_mse=tuple(float(m[s]) for m in mse[: stopping.epochs[s] + 1]),
            holdout_nll=tuple(float(m[s]) for m in nll[: stopping.epochs[s] + 1]),
            train_nll=tuple(float(m[s]) for m in train_nll[: stopping.epochs[s]]),
            seconds=seconds,
        )
        for s in range(len(num_train))
    ]
    return best_state, reports


# --------------------------------------------------------------------------- the loop, vmapped


@flax.struct.dataclass
class Choice:
    """What every seed executes at this evaluation.

    Attributes:
        params: (S, 36) genotypes.
        disagreement: (S,) predicted disagreement of the chosen candidates (0 otherwise).
        mode: (S,) int32 index into :data:`MODES`.
        fallback: (S,) no candidate passed the safety constraint (RF-QD).
    """

    params: Array
    disagreement: Array
    mode: Array
    fallback: Array


def _uniform_choice(params: Array, mode: int) -> Choice:
    """Every seed in ``mode`` with genotypes ``params`` (S, 36)."""
    num = params.shape[0]
    return Choice(params, jnp.zeros((num,)), jnp.full((num,), mode, jnp.int32), jnp.zeros((num,), bool))


@jax.jit
def _step_keys(keys: PRNGKey, evaluation: Array) -> PRNGKey:
    """(S, 4) step keys: ``split(fold_in(key, evaluation), 4)`` per seed, as ``Runner._keys``."""
    return jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, evaluation), 4))(keys)


@jax.jit
def _random_choice(keys: PRNGKey) -> Choice:
    """Uniformly random genotypes from the (S,) keys (random-init phase)."""
    return _uniform_choice(jax.vmap(lambda k: jax.random.uniform(k, (NUM_PARAMS,)))(keys), RANDOM)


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
    algorithm: str,
    recovery_fallback: bool,
    novelty_k: int,
    variation: VariationConfig,
) -> tuple[Choice, CandidateBuffer]:
    """``Runner._choose`` after a refill, for every seed; each option computed, one kept per seed.

    Returns:
        The choice and the candidate buffers with the executed candidates removed.
    """

    def one(key: PRNGKey, a: LoopArrays, pose: Array, ar: arenas.Arena, rec: Array) -> tuple[Choice, CandidateBuffer]:
        real, cand = a.real, a.candidates
        has_candidates = jnp.any(cand.mask)
        offspring = ask(key, real, variation)[0]
        recovery = real.genotypes[recover(pose, real.extras["local_end_pose"], is_filled(real), ar).index]
        if algorithm == "rf_qd":
            view = CandidateView(
                local_end_pose=cand.local_end_pose,
                disagreement=cand.disagreement,
                novelty=novelty(real, cand.descriptor, novelty_k),
                mask=cand.mask,
            )
            chosen = select(pose, view, ar, selection)
            index, fallback = chosen.index, chosen.fallback & has_candidates & ~rec
        else:
            index, fallback = _uniform_slot(key, cand.mask), jnp.zeros((), bool)
        to_recovery = rec | (fallback & recovery_fallback)
        execute_candidate = has_candidates & ~to_recovery
        remaining, params, disagreement = take(cand, index)
        choice = Choice(
            params=jnp.where(execute_candidate, params, jnp.where(to_recovery, recovery, offspring)),
            disagreement=jnp.where(execute_candidate, disagreement, 0.0),
            mode=jnp.where(to_recovery, RECOVERY, jnp.where(has_candidates, CANDIDATE, VARIATION)).astype(jnp.int32),
            fallback=fallback,
        )
        return choice, _tree_where(execute_candidate, remaining, cand)

    return jax.vmap(one)(keys, arrays, poses, arena, recovering)


@partial(jax.jit, static_argnames="model_step", donate_argnums=0)
def _record(
    arrays: LoopArrays, choice: Choice, result: BehaviourResult, model_step: int
) -> tuple[LoopArrays, dict[str, Array]]:
    """``Runner.step``'s bookkeeping after the execution, per seed.

    ``arrays`` is donated: the replay buffers are updated in place, not copied.

    Returns:
        The arrays (start state, replay buffer, archive updated) and per-seed (S,) outputs:
        ``status`` (AddStatus) and the archive summary.
    """

    def one(a: LoopArrays, c: Choice, r: BehaviourResult) -> tuple[LoopArrays, dict[str, Array]]:
        total, count = _record_start_state(a.start_state_sum, a.start_state_count, r)
        a = a.replace(
            start_state_sum=total, start_state_count=count, buffer=add_trajectory(a.buffer, r.trajectory, model_step)
        )
        archivable = c.mode != RECOVERY
        added, status = _add_to_archive(a.real, c.params, r, c.disagreement)
        real = _tree_where(archivable, added, a.real)
        return a.replace(real=real), {"status": jnp.where(archivable, status, AddStatus.NOT_ADDED)}

    arrays, out = jax.vmap(one)(arrays, choice, result)
    # Seed by seed: a vmapped sum over the cells rounds differently from the sequential one.
    return arrays, {**out, **jax.lax.map(_archive_summary, arrays.real)}


@partial(jax.jit, static_argnames="setup")
def _rescore(arrays: LoopArrays, setup: ImaginationSetup) -> CandidateBuffer:
    """Each non-empty candidate buffer re-predicted by its seed's retrained model."""

    def one(a: LoopArrays) -> CandidateBuffer:
        cand = a.candidates
        new = rescored(cand, predict(a.model_state, cand.params, a.start_state, setup))
        return _tree_where(jnp.any(cand.mask), new, cand)

    return jax.vmap(one)(arrays)


class BatchedRunner:
    """S seeds of one config in one process; one real evaluation per seed per :meth:`step`.

    Seed ``s`` behaves as ``Runner(replace(config, seed=s))`` (see the module docstring for
    how exactly).

    Attributes:
        config: the shared config (its ``seed`` is ignored).
        seeds: the S seeds, in row order.
        arena: the S arenas stacked (seeded column layouts).
        world: the S robots.
        arrays: the S runs' :class:`LoopArrays` stacked on a leading seed axis.
        counters: one :class:`Counters` per seed.
        last_train_reports: one report per seed of the last retraining.
    """

    def __init__(self, config: Config, seeds: list[int]) -> None:
        if not seeds or len(set(seeds)) != len(seeds):
            raise ValueError(f"seeds must be a non-empty list of distinct seeds, got {seeds}")
        configs = [replace(config, seed=s) for s in seeds]
        seed_arenas = [arenas.build_arena(c.arena, c.seed) for c in configs]
        self.config = config
        self.seeds = list(seeds)
        self.arena = stack_trees(seed_arenas)
        self.world = make_seed_worlds(config, seed_arenas)
        self.setup = ImaginationSetup.from_config(config)
        self.selection = SelectionParams.from_config(config.selection, config.arena.beta)
        self.reset_rule = reset_rule(config.loop.algorithm, config.arena.kind)
        self.arrays = stack_trees([init_arrays(c) for c in configs])
        self.counters = [Counters() for _ in seeds]
        self.last_train_reports: list[TrainReport] = []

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
        if self.evaluation < cfg.loop.random_init:
            return _random_choice(keys[:, 0])
        if cfg.loop.algorithm == "vanilla_qd":
            return _variation_choice(keys[:, 0], self.arrays, cfg.variation)
        distance, has_candidates = jax.device_get(
            (_signed_distances(self.arena, poses[:, :2]), jnp.any(self.arrays.candidates.mask, axis=-1))
        )
        # Runner._choose's rule, on the same (float64) numbers: recover within beta of the unsafe set.
        recovering = ~(distance.astype(np.float64) > cfg.arena.beta) & (cfg.loop.algorithm == "rf_qd")
        needed = ~recovering & ~has_candidates
        if needed.any():
            candidates, generations = _refill(
                keys[:, 1], self.arrays, needed, self.setup, cfg.imagination.candidate_capacity
            )
            self.arrays = self.arrays.replace(candidates=candidates)
            for c, refilled, gens in zip(self.counters, needed, np.asarray(generations)):
                c.refills += int(refilled)
                c.imagined_generations += int(gens)
        choice, candidates = _candidate_choice(
            keys[:, 0], self.arrays, poses, self.arena, self.selection, recovering,
            algorithm=cfg.loop.algorithm,
            recovery_fallback=cfg.selection.fallback == "recovery",
            novelty_k=cfg.repertoire.novelty_k,
            variation=cfg.variation,
        )
        self.arrays = self.arrays.replace(candidates=candidates)
        return choice

    def _retrain(self, keys: PRNGKey) -> None:
        arrays = self.arrays
        model_state, self.last_train_reports = train_seeds(arrays.model_state, arrays.buffer, keys, self.config.model)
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
        )
        model_based = cfg.loop.algorithm in MODEL_BASED
        for s, c in enumerate(self.counters):
            c.evaluations += 1
            c.added_new += int(out["status"][s] == AddStatus.NEW)
            c.added_improved += int(out["status"][s] == AddStatus.IMPROVED)
            c.collisions += int(out["collided"][s])
            c.discarded_nan += int(out["nan"][s])
            c.invalid += int(~out["valid"][s])
            c.steps_outside += int(end_distance[s] <= 0.0)
            c.recovery_steps += int(out["mode"][s] == RECOVERY)
            c.fallbacks += int(out["fallback"][s])
            c.empty_imagination += int(model_based and out["mode"][s] == VARIATION)
            c.resets += int(reset[s])
        return reset

    def _row(self, s: int, out: dict[str, np.ndarray], reset: bool) -> dict[str, Any]:
        """Seed ``s``'s log row, the fields of ``Runner.step``'s row plus ``seed``."""
        c = self.counters[s]
        row: dict[str, Any] = {
            "seed": self.seeds[s],
            "evaluation": c.evaluations,
            "mode": MODES[int(out["mode"][s])],
            "status": AddStatus(int(out["status"][s])).name.lower(),
        }
        row.update(dict(zip(("x", "y", "yaw"), out["end_pose"][s].tolist())))
        row.update(dict(zip(("start_x", "start_y"), out["start_pose"][s, :2].tolist())))
        row.update(dict(zip(("descriptor_x", "descriptor_y"), out["descriptor"][s].tolist())))
        row.update(
            fitness=float(out["fitness"][s]), valid=bool(out["valid"][s]), collided=bool(out["collided"][s]),
            end_distance=float(out["end_distance"][s]), reset=bool(reset), disagreement=float(out["disagreement"][s]),
        )
        row.update({k: float(out[k][s]) for k in ("qd_score", "coverage", "num_filled", "max_fitness")})
        row.update(c.as_dict())
        return row

    def step(self) -> list[dict[str, Any]]:
        """Execute one behaviour per seed and update everything; returns the S log rows."""
        cfg = self.config
        keys = _step_keys(self.arrays.key, self.evaluation)
        choice = self._choose(self.world.poses(), keys)
        result = self.world.execute(choice.params)
        self.arrays, recorded = _record(self.arrays, choice, result, cfg.model.model_step)
        end_distance = _signed_distances(self.arena, result.end_pose[:, :2])
        out = jax.device_get({
            **recorded, "end_distance": end_distance,
            "mode": choice.mode, "fallback": choice.fallback, "disagreement": choice.disagreement,
            "end_pose": result.end_pose, "start_pose": result.start_pose, "descriptor": result.descriptor,
            "fitness": result.fitness, "valid": result.valid, "collided": result.collided, "nan": result.nan,
        })
        reset = self._count(out)
        if reset.any():
            self.world.reset(reset)
        since = self.evaluation - cfg.loop.random_init
        if cfg.loop.algorithm in MODEL_BASED and since >= 0 and since % cfg.loop.retrain_every == 0:
            self._retrain(keys[:, 2])
        return [self._row(s, out, bool(reset[s])) for s in range(len(self.seeds))]
