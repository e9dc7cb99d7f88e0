"""The CMA-ME emitter: E distributions at elites, clipped samples, ranking by its objective, restarts."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.qd import AddStatus, CMAMEEmitter, ExtraObjective, FitnessObjective, Scores, add, grid_repertoire
from rfqd_jax.qd import cma_es
from rfqd_jax.qd.cma_hyperparameters import cma_hyperparameters

G = 6
EMITTER = CMAMEEmitter(num_emitters=3, population=10, sigma0=0.2, objective=ExtraObjective("first_gene"))


def archive():
    genotypes = jax.random.uniform(jax.random.key(0), (30, G), minval=0.3, maxval=0.7)
    descriptors = jax.random.uniform(jax.random.key(1), (30, 2), minval=-1.0, maxval=1.0)
    rep, _ = add(grid_repertoire((10, 10), G, -1.0, 1.0), genotypes, descriptors, -jnp.sum(genotypes, -1))
    return rep


def scores_of(genotypes: jax.Array) -> Scores:
    return Scores(jnp.zeros((genotypes.shape[0], 2)), jnp.zeros(genotypes.shape[0]), jnp.ones(genotypes.shape[0], bool),
                  {"first_gene": genotypes[:, 0]})


def test_init_starts_every_distribution_at_an_elite_with_the_documented_keys() -> None:
    rep, key = archive(), jax.random.key(5)
    state = EMITTER.init(key, rep)
    start, loop_key = jax.random.split(key)
    hp = cma_hyperparameters(G, 10, 0.2)
    expected = jax.vmap(cma_es.init, in_axes=(0, None, None))(jax.random.split(start, 3), rep, hp)
    np.testing.assert_array_equal(np.asarray(state.emitters.mean), np.asarray(expected.mean))
    np.testing.assert_array_equal(jax.random.key_data(state.key), jax.random.key_data(loop_key))
    elites = np.asarray(rep.genotypes)[np.isfinite(np.asarray(rep.fitnesses))]
    for mean in np.asarray(state.emitters.mean):
        assert np.any(np.all(elites == mean, axis=1))
    assert EMITTER.batch_size == 30


def test_emit_returns_the_clipped_samples_emitter_major() -> None:
    rep = archive()
    state = EMITTER.init(jax.random.key(2), rep)
    genotypes, after = EMITTER.emit(rep, state)
    _, ask_key, update_key = jax.random.split(state.key, 3)
    samples = jax.vmap(cma_es.ask)(state.emitters, jax.random.split(ask_key, 3))
    np.testing.assert_array_equal(np.asarray(after.samples), np.asarray(samples))
    np.testing.assert_array_equal(np.asarray(genotypes), np.clip(np.asarray(samples).reshape(30, G), 0, 1))
    np.testing.assert_array_equal(jax.random.key_data(after.update_key), jax.random.key_data(update_key))


def test_state_update_climbs_the_objective_and_restarts_where_nothing_was_added() -> None:
    rep = archive()
    state = EMITTER.init(jax.random.key(3), rep)
    genotypes, state = EMITTER.emit(rep, state)
    added = jnp.full((30,), AddStatus.NEW, jnp.int8)
    updated = EMITTER.state_update(state, rep, genotypes, scores_of(genotypes), added)
    # every distribution's mean moves towards its samples of larger first gene
    assert np.all(np.asarray(updated.emitters.mean[:, 0]) > np.asarray(state.emitters.mean[:, 0]))
    assert np.all(np.asarray(updated.emitters.generation) == 1) and np.all(np.asarray(updated.emitters.restarts) == 0)
    # the minimising objective moves them the other way
    down = CMAMEEmitter(3, 10, 0.2, ExtraObjective("first_gene", maximise=False))
    lowered = down.state_update(state, rep, genotypes, scores_of(genotypes), added)
    assert np.all(np.asarray(lowered.emitters.mean[:, 0]) < np.asarray(state.emitters.mean[:, 0]))
    # the second distribution's samples were not added: it alone restarts at an elite
    status = added.at[10:20].set(AddStatus.NOT_ADDED)
    mixed = EMITTER.state_update(state, rep, genotypes, scores_of(genotypes), status)
    np.testing.assert_array_equal(np.asarray(mixed.emitters.restarts), [0, 1, 0])
    np.testing.assert_array_equal(np.asarray(mixed.emitters.generation), [1, 0, 1])


def test_fitness_objective_and_vmap_over_seeds() -> None:
    rep = archive()
    emitter = CMAMEEmitter(2, 10, 0.1, FitnessObjective())

    def generation(key: jax.Array) -> jax.Array:
        genotypes, state = emitter.emit(rep, emitter.init(key, rep))
        scores = Scores(jnp.zeros((20, 2)), -jnp.sum(genotypes, -1), jnp.ones(20, bool), {})
        status = jnp.full((20,), AddStatus.IMPROVED, jnp.int8)
        return emitter.state_update(state, rep, genotypes, scores, status).emitters.mean, state.emitters.mean

    keys = jax.random.split(jax.random.key(8), 3)
    batched, before = jax.vmap(generation)(keys)
    for i, k in enumerate(keys):
        np.testing.assert_allclose(np.asarray(batched[i]), np.asarray(generation(k)[0]), atol=1e-6)
    # fitness -sum(genes): the means move to smaller gene sums
    assert np.all(np.asarray(batched).sum(-1) < np.asarray(before).sum(-1))
