"""MAP-Elites on a cheap analytic 36-D task: coverage reached, equivalence of the drivers
(step, fused_step, run, run_until) for both emitters, ask/tell semantics, and no
recompilation across calls of the same shapes."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.qd import (
    AddStatus,
    CMAMEEmitter,
    IsoLineDDEmitter,
    VariationParams,
    add,
    archive_stats,
    ask,
    fused_step,
    grid_repertoire,
    init,
    num_filled,
    run,
    run_until,
    start,
    step,
    tell,
)

from tests.helpers import count_compiles

GENES = 36


def analytic_task(params: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, dict]:
    """Descriptor: means of the two gene halves mapped to [-1.5, 1.5]; fitness in [-pi, 0]."""
    half = params.shape[-1] // 2
    means = jnp.stack([params[:, :half].mean(-1), params[:, half:].mean(-1)], axis=-1)
    fitness = -math.pi * jnp.sum((params - 0.5) ** 2, axis=-1) / (0.25 * params.shape[-1])
    return 3.0 * means - 1.5, fitness, jnp.ones(params.shape[0], bool), {}


def numpy_task(params: jax.Array) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The same task in numpy, standing in for a non-JAX evaluator."""
    p = np.asarray(params, np.float32)
    means = np.stack([p[:, :18].mean(-1), p[:, 18:].mean(-1)], axis=-1)
    fitness = -np.float32(math.pi) * np.sum((p - 0.5) ** 2, axis=-1) / np.float32(9.0)
    return 3.0 * means - 1.5, fitness, np.ones(len(p), bool), {}


BATCH = 100
EMITTERS = {"iso_line_dd": IsoLineDDEmitter(BATCH), "cma_me": CMAMEEmitter(num_emitters=2, population=50, sigma0=0.05)}


@pytest.fixture(scope="module")
def started():
    """Initial state from 100 random genotypes (seed 0), Iso+LineDD offspring of 100 per generation."""
    init_key, emitter_key = jax.random.split(jax.random.key(0))
    genotypes = jax.random.uniform(init_key, (BATCH, GENES))
    return init(emitter_key, grid_repertoire((50, 50), GENES), genotypes, analytic_task, EMITTERS["iso_line_dd"])


@pytest.fixture(scope="module")
def ran(started):
    """400 scanned generations from ``started``."""
    state, _ = started
    return run(state, analytic_task, 400)


def test_map_elites_reaches_measured_coverage_on_analytic_task(started, ran) -> None:
    state, status = started
    start = archive_stats(state.repertoire)
    assert int(start.num_filled) == int(jnp.sum(status == AddStatus.NEW))
    assert float(start.coverage) < 0.05  # measured 0.0328: 82 cells from 100 random genotypes
    final_state, log = ran
    coverage = np.asarray(log.stats.coverage)
    # Measured 2026-12-22 (CPU): 0.928 for this seed; min 0.892, median 0.927 over seeds 0-19.
    assert coverage[-1] >= 0.80
    assert coverage[99] >= 0.30  # measured 0.493 after 100 generations
    assert np.all(np.diff(coverage) >= 0) and np.all(np.diff(np.asarray(log.stats.qd_score)) >= 0)
    filled = int(start.num_filled) + np.cumsum(np.asarray(log.num_new))
    np.testing.assert_array_equal(np.asarray(log.stats.num_filled), filled)
    assert int(final_state.generation) == 400
    assert float(log.stats.max_fitness[-1]) <= 0.0
    assert float(archive_stats(final_state.repertoire).coverage) == coverage[-1]


@pytest.mark.parametrize("name", EMITTERS)
def test_step_fused_step_and_run_until_reproduce_run(started, name: str) -> None:
    repertoire = started[0].repertoire
    state = start(jax.random.key(1), repertoire, EMITTERS[name])
    by_run, _ = run(state, analytic_task, 10)
    by_fused, by_step, by_numpy = state, state, state
    for _ in range(10):
        by_fused, _ = fused_step(by_fused, analytic_task)
        by_step, _ = step(by_step, analytic_task)
        by_numpy, _ = step(by_numpy, numpy_task)
    by_until, added, generations = jax.jit(lambda s: run_until(s, analytic_task, 10**6, 10))(state)
    # Same keys, same offspring; fitnesses may differ in the last bit between compilations.
    expected = by_run.repertoire
    assert int(num_filled(expected)) > int(num_filled(repertoire))
    for other in (by_fused.repertoire, by_step.repertoire, by_numpy.repertoire, by_until.repertoire):
        np.testing.assert_array_equal(np.asarray(other.fitnesses) > -np.inf, np.asarray(expected.fitnesses) > -np.inf)
        np.testing.assert_allclose(np.asarray(other.fitnesses), np.asarray(expected.fitnesses), rtol=1e-6)
        np.testing.assert_allclose(np.asarray(other.genotypes), np.asarray(expected.genotypes), atol=1e-6)
    assert int(by_fused.generation) == int(by_step.generation) == int(by_run.generation) == 10
    assert int(generations) == 10 and int(by_until.generation) == 10 and int(added) > 0


@pytest.mark.parametrize("name", EMITTERS)
def test_run_until_stops_after_the_generation_that_reaches_num_added(started, name: str) -> None:
    state = start(jax.random.key(2), started[0].repertoire, EMITTERS[name])
    until = jax.jit(run_until, static_argnums=1)
    _, log = run(state, analytic_task, 30)
    additions = np.cumsum(np.asarray(log.num_new) + np.asarray(log.num_improved))
    target = int(additions[4]) + 1  # first reached after generation 6 or later
    stop = int(np.argmax(additions >= target))
    final, added, generations = until(state, analytic_task, target, 30)
    assert int(generations) == stop + 1 and int(added) == int(additions[stop]) >= target
    assert int(num_filled(final.repertoire)) == int(log.stats.num_filled[stop])
    # a cap below that stops at the cap; a second call counts its own generations
    capped, _, capped_generations = until(state, analytic_task, target, 3)
    assert int(capped_generations) == 3
    _, _, more = until(capped, analytic_task, 10**6, 2)
    assert int(more) == 2


def test_cma_me_fills_cells_around_its_elites(started) -> None:
    state, _ = started
    final, log = run(start(jax.random.key(3), state.repertoire, EMITTERS["cma_me"]), analytic_task, 100)
    filled = np.asarray(log.stats.num_filled)
    assert np.all(np.diff(filled) >= 0) and filled[-1] > 2 * int(num_filled(state.repertoire))
    # the restarts picked new elites: nothing non-finite is ever kept
    assert bool(jnp.all(jnp.isfinite(final.emitter_state.emitters.mean)))


def test_fused_step_compiles_once(started) -> None:
    state, _ = started
    state, _ = fused_step(state, analytic_task)
    with count_compiles() as compiles:
        for _ in range(5):
            state, status = fused_step(state, analytic_task)
        status.block_until_ready()
    assert compiles() == 0


def test_tell_statuses_follow_the_insertion_rule() -> None:
    rep = grid_repertoire((50, 50), GENES, extras={"disagreement": jnp.float32(0.0)})
    genotype = jnp.full((GENES,), 0.5)
    rep, status = tell(rep, genotype, jnp.array([0.1, 0.1]), jnp.float32(-1.0), jnp.bool_(True), {"disagreement": 0.3})
    assert int(status) == AddStatus.NEW
    rep, status = tell(rep, genotype, jnp.array([0.1, 0.1]), jnp.float32(-2.0), jnp.bool_(True), {"disagreement": 0.4})
    assert int(status) == AddStatus.NOT_ADDED
    rep, status = tell(rep, genotype, jnp.array([0.1, 0.1]), jnp.float32(-0.5), jnp.bool_(False), {"disagreement": 0.5})
    assert int(status) == AddStatus.NOT_ADDED
    rep, status = tell(rep, genotype, jnp.array([0.1, 0.1]), jnp.float32(-0.5), jnp.bool_(True), {"disagreement": 0.6})
    assert int(status) == AddStatus.IMPROVED
    cell = 26 * 50 + 26
    assert float(rep.fitnesses[cell]) == -0.5 and int(num_filled(rep)) == 1
    np.testing.assert_allclose(float(rep.extras["disagreement"][cell]), 0.6)


def test_ask_tell_loop_never_recompiles_and_fills_the_archive() -> None:
    variation = VariationParams(iso_sigma=0.01, line_sigma=0.2)
    init_key, key = jax.random.split(jax.random.key(3))
    seeds = jax.random.uniform(init_key, (20, GENES))
    rep, _ = add(grid_repertoire((50, 50), GENES), seeds, *analytic_task(seeds)[:2])
    evaluate = jax.jit(lambda g: tuple(v[0] for v in analytic_task(g)[:3]))
    keys = list(jax.random.split(key, 60))

    def one(rep, k):
        genotype = ask(k, rep, variation)
        descriptor, fitness, valid = evaluate(genotype)
        return genotype, tell(rep, genotype, descriptor, fitness, valid)

    genotype, (rep, _) = one(rep, keys[0])
    assert genotype.shape == (1, GENES) and bool(jnp.all((genotype >= 0) & (genotype <= 1)))
    before = int(num_filled(rep))
    with count_compiles() as compiles:
        statuses = []
        for k in keys[1:]:
            _, (rep, status) = one(rep, k)
            statuses.append(int(status))
    assert compiles() == 0
    assert int(num_filled(rep)) == before + statuses.count(AddStatus.NEW)
    assert statuses.count(AddStatus.NEW) > 5
