"""The reset-free loop (paper Algorithm 1) for S >= 1 runs: the plain Python loop over real evaluations.

:class:`Runner` holds S runs of one config that differ only in their seed (a single run is
S = 1): their states stacked on a leading seed axis, their arenas and their robots. One
:meth:`Runner.step` executes one real evaluation for every run: the jitted step of
:mod:`rfqd_jax.algorithms.seed_step` chooses each run's behaviour, the world executes all of them
(:mod:`rfqd_jax.world.seed_worlds`: one call for the S robots), the jitted step records the
outcomes, and every ``loop.retrain_every`` evaluations the models are retrained. Python
holds only this loop and the few host reads that decide whether to run imagination at all
(a refill for the runs whose buffer is empty) and which robots to put back.

A run decides as it would alone: all its random draws come from its own key and the
evaluation index, and imagination and retraining run per run (a vmapped while loop runs until
the slowest run is done with each run's carry frozen when its own condition fails; early
stopping per run by masks).

Every algorithm starts with ``loop.random_init`` uniformly random genotypes; RF-QD's recovery
policy guards this phase too, as soon as the real archive holds an entry (Algorithm 1 is
silent on safety there). Every executed behaviour, recovery ones too, enters the replay
buffer; only valid ones that were not recovery moves can enter the real archive.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from rfqd_jax import arenas
from rfqd_jax.algorithms.imagined_qd import ImaginationSetup
from rfqd_jax.algorithms.rows import log_rows
from rfqd_jax.algorithms.run_state import RunState, init_run_states, seed_step_keys
from rfqd_jax.algorithms.seed_step import seed_choose, seed_plan, seed_record, seed_refill, seed_rescore
from rfqd_jax.algorithms.step import Choice
from rfqd_jax.algorithms.step_setup import StepSetup
from rfqd_jax.algorithms.variants import Choosing
from rfqd_jax.config import Config, ConfigError
from rfqd_jax.model.training import TrainReport, train
from rfqd_jax.seed_axis import stack_trees
from rfqd_jax.selection.policy import SelectionParams
from rfqd_jax.sharding import (
    check_divisible,
    first_device,
    initialize_distributed,
    leading_sharding,
    mesh_from_config,
    process_seeds,
    replicate,
    shard_leading,
)
from rfqd_jax.types import Array, PRNGKey
from rfqd_jax.world.seed_worlds import SeedWorlds, make_seed_worlds


class Runner:
    """S runs of one config, one per seed; one real evaluation of every run per :meth:`step`.

    With ``config.parallel.devices`` other than 1 and S a multiple of the device count, every
    array with a seed axis (run states, arenas, MJX data) is split over a 1-D mesh of devices
    (:mod:`rfqd_jax.sharding`); a single run (S = 1) splits the candidate batch of its imagined
    generations instead. With ``parallel.distributed`` the process joins a ``jax.distributed``
    job and keeps its contiguous share of ``seeds``.

    Attributes:
        config: the shared config (its ``seed`` is that of a single run; ``seeds`` decide).
        seeds: the S seeds (this process's share), in row order.
        mesh: the devices the seed axis (or a single run's imagination) is split over (None: one device).
        arena: the S arenas stacked (column layouts are seeded).
        world: the S robots.
        state: the S runs' :class:`~rfqd_jax.algorithms.run_state.RunState` stacked.
        evaluation: evaluations executed so far (the same for every run).
        last_train_reports: one report per run of the last retraining (None before it).
    """

    def __init__(self, config: Config, seeds: list[int] | None = None, world: SeedWorlds | None = None) -> None:
        if seeds is None and config.parallel.distributed:
            raise ConfigError("parallel.distributed: one run does not span hosts (the seeds of several do); allowed: false")
        seeds = [config.seed] if seeds is None else list(seeds)
        if not seeds or len(set(seeds)) != len(seeds):
            raise ValueError(f"seeds must be a non-empty list of distinct seeds, got {seeds}")
        initialize_distributed(config.parallel)
        seeds = process_seeds(seeds)
        self.mesh = mesh_from_config(config.parallel)
        # the mesh the seed axis is split over; a single run's imagination batch is split instead
        self._seed_mesh = self.mesh if self.mesh is not None and len(seeds) > 1 else None
        if self._seed_mesh is not None:
            check_divisible(len(seeds), self._seed_mesh, "seeds")
        seed_arenas = [arenas.build_arena(config.arena, s) for s in seeds]
        self.config = config
        self.seeds = seeds
        self.world = world if world is not None else make_seed_worlds(config, seed_arenas, self._seed_mesh)
        split_batch = None if self.mesh is None or self._seed_mesh is not None else leading_sharding(self.mesh)
        self.setup = StepSetup.from_config(config, ImaginationSetup.from_config(config, split_batch))
        self.selection = SelectionParams.from_config(config.selection, config.arena.beta)
        self.arena, self.state = self.place((stack_trees(seed_arenas), init_run_states(config, seeds)))
        self.evaluation = 0
        self.last_train_reports: list[TrainReport | None] = [None] * len(seeds)

    @property
    def done(self) -> bool:
        """The evaluation budget is spent."""
        return self.evaluation >= self.config.loop.budget

    def place(self, tree: Any) -> Any:
        """``tree`` (leading seed axis) split over the mesh, or committed to the first device.

        Committed: jit compiles again for an argument that is merely uncommitted (fresh or
        restored arrays), and an MJX world's outputs are committed.
        """
        return shard_leading(tree, self._seed_mesh) if self._seed_mesh is not None else jax.device_put(tree, first_device())

    def restored(self, state: RunState) -> None:
        """Continue from ``state`` (a checkpoint's run state, placed here)."""
        self.state = self.place(state)
        self.evaluation = int(np.asarray(self.state.counters.evaluations)[0])

    def _refill(self, keys: PRNGKey, needed: np.ndarray | Array, fallback: bool) -> None:
        """Refill the buffers of the ``needed`` (S,) runs by imagination (``fallback``: :func:`~rfqd_jax.algorithms.step.refill`'s)."""
        state = self.state
        if self.mesh is not None and self._seed_mesh is None:  # a single run's imagination batch split over devices
            keys, state, needed = replicate((keys, state, needed), self.mesh)
        state = seed_refill(keys, state, needed, self.setup, np.bool_(fallback), self._seed_mesh)
        self.state = self.place(state)

    def _choose(self, keys: tuple[PRNGKey, ...], poses: Array) -> Choice:
        """Every run's behaviour; refills the buffers that need it (and, with
        ``selection.refill_on_fallback``, those with no passing candidate) first."""
        initialising = self.evaluation < self.config.loop.random_init
        plan = seed_plan(self.state, poses, self.arena, initialising, self.setup)
        needed = np.zeros(len(self.seeds), bool)
        if self.setup.algorithm.uses_model and not initialising:
            needed = np.asarray(plan.needs_refill)
            if needed.any():
                self._refill(keys[1], needed, fallback=False)
        choice, remaining = seed_choose(keys[0], self.state, poses, self.arena, self.selection, plan, initialising, self.setup)
        if self.setup.algorithm.chooses is Choosing.SELECTION and self.config.selection.refill_on_fallback and not initialising:
            again = np.asarray(choice.fallback) & ~needed  # a run that refilled this step does not again
            if again.any():
                # a run that kept its buffer chooses again from the same state and key: the same choice
                self._refill(keys[1], again, fallback=True)
                choice, remaining = seed_choose(keys[0], self.state, poses, self.arena, self.selection, plan, initialising, self.setup)
        self.state = self.state.replace(candidates=remaining)
        return choice

    def _retrain(self, keys: PRNGKey) -> None:
        """Retrain every run's model (early stopping per run) and re-predict its candidates."""
        model_state, self.last_train_reports = train(
            self.state.model_state, self.state.buffer, keys, self.config.model, mesh=self._seed_mesh
        )
        self.state = seed_rescore(self.state, model_state, self.setup)

    def step(self) -> list[dict[str, Any]]:
        """Execute one behaviour per run and update everything; returns the S log rows (``seed`` first)."""
        loop = self.config.loop
        keys = seed_step_keys(self.state.key, self.evaluation)
        choice = self._choose(keys, self.world.poses())
        result = self.world.execute(choice.params)
        self.state, out = seed_record(self.state, choice, result, self.arena, self.setup)
        out = jax.device_get(out)  # one host read of every value the rows need
        self.evaluation += 1
        if out["reset"].any():
            self.world.reset(out["reset"])
        since = self.evaluation - loop.random_init
        if self.setup.algorithm.uses_model and since >= 0 and since % loop.retrain_every == 0:
            self._retrain(keys[2])
            out["counters"] = jax.device_get(self.state.counters)  # the row counts this retraining
        return log_rows(out, self.seeds)
