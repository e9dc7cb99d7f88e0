"""The Iso+LineDD emitter: its draws are variation.emit's from its own key, and it vmaps over seeds."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.qd import AddStatus, IsoLineDDEmitter, Scores, VariationParams, add, emit, grid_repertoire

EMITTER = IsoLineDDEmitter(batch_size=8, variation=VariationParams(iso_sigma=0.05, line_sigma=0.3))


def archive() -> jax.Array:
    genotypes = jax.random.uniform(jax.random.key(0), (30, 6))
    descriptors = jax.random.uniform(jax.random.key(1), (30, 2), minval=-1.0, maxval=1.0)
    rep, _ = add(grid_repertoire((10, 10), 6, -1.0, 1.0), genotypes, descriptors, -jnp.sum(genotypes, -1))
    return rep


def test_each_generation_splits_the_key_once_and_draws_variation_offspring() -> None:
    rep, key = archive(), jax.random.key(4)
    state = EMITTER.init(key, rep)
    first, state = EMITTER.emit(rep, state)
    second, state = EMITTER.emit(rep, state)
    k1, draw1 = jax.random.split(key)
    k2, draw2 = jax.random.split(k1)
    np.testing.assert_array_equal(np.asarray(first), np.asarray(emit(draw1, rep, 8, EMITTER.variation)))
    np.testing.assert_array_equal(np.asarray(second), np.asarray(emit(draw2, rep, 8, EMITTER.variation)))
    np.testing.assert_array_equal(jax.random.key_data(state.key), jax.random.key_data(k2))
    # the offspring lie between and around elites of the archive, inside [0, 1]
    assert first.shape == (8, 6) and bool(jnp.all((first >= 0) & (first <= 1)))
    assert not np.array_equal(np.asarray(first), np.asarray(second))


def test_state_update_keeps_the_state_and_an_empty_archive_gives_nan() -> None:
    rep = archive()
    state = EMITTER.init(jax.random.key(1), rep)
    genotypes, after = EMITTER.emit(rep, state)
    scores = Scores(jnp.zeros((8, 2)), jnp.zeros(8), jnp.ones(8, bool), {})
    status = jnp.full((8,), AddStatus.NEW, jnp.int8)
    kept = EMITTER.state_update(after, rep, genotypes, scores, status)
    np.testing.assert_array_equal(jax.random.key_data(kept.key), jax.random.key_data(after.key))
    empty = grid_repertoire((10, 10), 6, -1.0, 1.0)
    nan, _ = EMITTER.emit(empty, EMITTER.init(jax.random.key(1), empty))
    assert bool(jnp.all(jnp.isnan(nan)))


def test_init_and_emit_vmap_over_seeds() -> None:
    rep = archive()
    keys = jax.random.split(jax.random.key(9), 3)
    batched, _ = jax.vmap(lambda k: EMITTER.emit(rep, EMITTER.init(k, rep)))(keys)
    for i, k in enumerate(keys):
        alone, _ = EMITTER.emit(rep, EMITTER.init(k, rep))
        np.testing.assert_array_equal(np.asarray(batched[i]), np.asarray(alone))
