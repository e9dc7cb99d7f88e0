"""The step of :mod:`rfqd_jax.algorithms.step` over a leading seed axis: the jitted functions the runner calls.

Each maps the one-run function over S runs (``jax.vmap``), with the runs' states, poses,
arenas and keys carrying the seed axis and the settings shared. One dispatch per function
per evaluation, whatever S.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.sharding import Mesh

from rfqd_jax import arenas
from rfqd_jax.algorithms.run_state import RunState
from rfqd_jax.algorithms.step import Choice, choose, plan, record, refill, rescore
from rfqd_jax.algorithms.step_setup import StepSetup
from rfqd_jax.qd.metrics import archive_stats
from rfqd_jax.qd.repertoire import Repertoire
from rfqd_jax.seed_axis import map_seeds
from rfqd_jax.types import Array, PRNGKey
from rfqd_jax.world.base import BehaviourResult


def _summary(real: Repertoire) -> dict[str, Array]:
    """The archive's () ``qd_score``, ``coverage``, ``num_filled`` and ``max_fitness`` for the log."""
    stats = archive_stats(real)
    return {"qd_score": stats.qd_score, "coverage": stats.coverage, "num_filled": stats.num_filled, "max_fitness": stats.max_fitness}


seed_plan = jax.jit(jax.vmap(plan, in_axes=(0, 0, 0, None, None)), static_argnames="setup")
""":func:`plan` for S runs: states, poses (S, 3) and arenas with a seed axis, ``initialising`` () shared."""


@partial(jax.jit, static_argnames=("setup", "mesh"))
def seed_refill(
    keys: PRNGKey, state: RunState, needed: Array, setup: StepSetup, fallback: Array, mesh: Mesh | None = None
) -> RunState:
    """:func:`refill` for S runs with (S,) keys and ``needed``; the runs not in need keep their state.

    ``fallback`` (): whether these are the second-chance refills of :func:`refill`.

    The seeds are mapped as ``setup.seed_mapping`` (``model.seed_mapping``) says: ``map`` runs
    imagination only for the runs that need it, one after the other, each as the unbatched
    computation (bit for bit its imagination alone); ``vmap`` imagines for all S at once and
    keeps the needed runs' results (the others' work is discarded). ``mesh``: the devices the
    seed axis is split over, if it is.
    """

    def one(key: PRNGKey, run: RunState, need: Array) -> RunState:
        if setup.seed_mapping == "vmap":
            return refill(key, run, need, setup, fallback)
        return jax.lax.cond(need, lambda r: refill(key, r, need, setup, fallback), lambda r: r, run)

    return map_seeds(one, (keys, state, needed), setup.seed_mapping, mesh)


seed_choose = jax.jit(jax.vmap(choose, in_axes=(0, 0, 0, 0, None, 0, None, None)), static_argnames="setup")
""":func:`choose` for S runs (``selection`` and ``initialising`` shared)."""


@partial(jax.jit, static_argnames="setup", donate_argnums=0)
def seed_record(
    state: RunState, choice: Choice, result: BehaviourResult, arena: arenas.Arena, setup: StepSetup
) -> tuple[RunState, dict[str, Array]]:
    """:func:`record` for S runs, each run's archive summary, buffer count and counters, in one dispatch.

    The summaries are computed run by run (``lax.map``): a vmapped sum over the cells would
    round differently from a single run's. ``state`` is donated: the replay buffers and
    archives are updated in place.
    """
    state, out = jax.vmap(lambda s, c, r, a: record(s, c, r, a, setup))(state, choice, result, arena)
    summary = jax.lax.map(_summary, state.real)
    return state, {**out, **summary, "candidates": jnp.sum(state.candidates.mask, axis=1), "counters": state.counters}


seed_rescore = jax.jit(jax.vmap(rescore, in_axes=(0, 0, None)), static_argnames="setup")
""":func:`rescore` for S runs."""
