"""Repertoire: cell lookup, insertion rules, parent sampling and novelty, checked by value."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rfqd_jax.qd import (
    AddStatus,
    add,
    cell_index,
    cvt_repertoire,
    grid_repertoire,
    is_filled,
    nearest_centroid,
    novelty,
    num_filled,
    sample_parents,
)

from tests.helpers import count_compiles

NEW, IMPROVED, NOT = int(AddStatus.NEW), int(AddStatus.IMPROVED), int(AddStatus.NOT_ADDED)


def test_grid_cell_index_matches_hand_computation() -> None:
    rep = grid_repertoire((50, 50), 2, -1.5, 1.5)
    # Cell width 0.06 per axis; index = row * 50 + col, row from the first descriptor.
    descriptors = jnp.array(
        [
            [-1.5, -1.5],  # lower corner -> (0, 0)
            [1.5, 1.5],  # upper corner is closed -> (49, 49)
            [0.0, 0.0],  # exact inner border belongs to the upper cell -> (25, 25)
            [-1.47, 1.47],  # inside (0, 49)
            [0.031, -0.031],  # (25, 24)
            [-9.0, 9.0],  # outside: clipped to (0, 49)
            [2.0, -0.7],  # clipped row 49; col floor(0.8 / 0.06) = 13
            [-1.0, 0.5],  # row floor(0.5 / 0.06) = 8, col floor(2.0 / 0.06) = 33
        ]
    )
    expected = [0, 2499, 25 * 50 + 25, 49, 25 * 50 + 24, 49, 49 * 50 + 13, 8 * 50 + 33]
    np.testing.assert_array_equal(np.asarray(cell_index(rep, descriptors)), expected)


def test_grid_centroids_are_cell_centres_in_index_order() -> None:
    rep = grid_repertoire((3, 4), 1, (0.0, -2.0), (3.0, 2.0))
    assert rep.centroids.shape == (12, 2)
    np.testing.assert_allclose(rep.centroids[0], [0.5, -1.5])
    np.testing.assert_allclose(rep.centroids[1], [0.5, -0.5])
    np.testing.assert_allclose(rep.centroids[4], [1.5, -1.5])
    np.testing.assert_array_equal(np.asarray(cell_index(rep, rep.centroids)), np.arange(12))


def test_add_with_clashes_and_incumbents_gives_hand_computed_archive() -> None:
    rep = grid_repertoire((2, 2), 2, 0.0, 2.0, extras={"tag": 0.0})
    # Cells: 0=(0.5,0.5) 1=(0.5,1.5) 2=(1.5,0.5) 3=(1.5,1.5).
    first_g = jnp.array([[0.1, 0.1], [0.2, 0.2], [0.3, 0.3]])
    first_d = jnp.array([[0.2, 0.3], [0.4, 0.4], [1.6, 1.6]])
    first_f = jnp.array([-1.0, -0.5, -2.0])
    rep, status = add(rep, first_g, first_d, first_f, {"tag": jnp.array([1.0, 2.0, 3.0])}, jnp.ones(3, bool))
    # Entries 0 and 1 clash in cell 0: entry 1 (higher fitness) wins.
    np.testing.assert_array_equal(np.asarray(status), [NOT, NEW, NEW])
    np.testing.assert_array_equal(np.asarray(rep.fitnesses), [-0.5, -np.inf, -np.inf, -2.0])

    g = jnp.array([[0.4, 0.4], [0.5, 0.5], [0.6, 0.6], [0.7, 0.7], [0.8, 0.8], [0.9, 0.9]])
    d = jnp.array([[0.1, 0.1], [0.9, 0.9], [1.9, 1.9], [0.1, 1.9], [0.5, 1.5], [1.5, 1.5]])
    f = jnp.array([-0.6, -0.1, -3.0, -0.7, -0.7, -2.0])
    tags = jnp.array([10.0, 11.0, 12.0, 13.0, 14.0, 15.0])
    rep, status = add(rep, g, d, f, {"tag": tags}, jnp.ones(6, bool))
    # cell 0: incumbent -0.5; entry 0 (-0.6) loses the batch, entry 1 (-0.1) beats the incumbent.
    # cell 3: incumbent -2.0; entry 2 (-3.0) is worse, entry 5 (-2.0) only ties: neither enters.
    # cell 1: empty; entries 3 and 4 tie at -0.7: the lower batch index (3) wins.
    np.testing.assert_array_equal(np.asarray(status), [NOT, IMPROVED, NOT, NEW, NOT, NOT])
    np.testing.assert_array_equal(np.asarray(rep.fitnesses), np.float32([-0.1, -0.7, -np.inf, -2.0]))
    np.testing.assert_allclose(rep.genotypes, [[0.5, 0.5], [0.7, 0.7], [0.0, 0.0], [0.3, 0.3]])
    np.testing.assert_allclose(rep.descriptors, [[0.9, 0.9], [0.1, 1.9], [0.0, 0.0], [1.6, 1.6]])
    np.testing.assert_array_equal(np.asarray(rep.extras["tag"]), [11.0, 13.0, 0.0, 3.0])
    np.testing.assert_array_equal(np.asarray(is_filled(rep)), [True, True, False, True])
    assert int(num_filled(rep)) == 3


def test_invalid_and_non_finite_entries_are_never_added() -> None:
    rep = grid_repertoire((2, 2), 2, 0.0, 2.0)
    g = jnp.array([[0.1, 0.1], [0.2, jnp.nan], [0.3, 0.3], [0.4, 0.4], [0.5, 0.5], [0.6, 0.6], [0.7, 0.7]])
    d = jnp.array([[0.5, 0.5], [0.5, 0.5], [jnp.inf, 0.5], [0.5, 0.5], [0.5, 0.5], [0.5, 0.5], [1.5, 1.5]])
    f = jnp.array([9.0, 8.0, 7.0, jnp.nan, jnp.inf, -jnp.inf, 1.0])
    valid = jnp.array([False, True, True, True, True, True, True])
    rep, status = add(rep, g, d, f, None, valid)
    # Only entry 6 is valid with finite genotype, descriptor and fitness.
    np.testing.assert_array_equal(np.asarray(status), [NOT] * 6 + [NEW])
    np.testing.assert_array_equal(np.asarray(rep.fitnesses), np.float32([-np.inf, -np.inf, -np.inf, 1.0]))


def test_out_of_bounds_descriptor_goes_to_border_cell_and_is_stored_unclipped() -> None:
    rep = grid_repertoire((2, 2), 1, 0.0, 2.0)
    rep, status = add(rep, jnp.array([[0.3]]), jnp.array([[5.0, -1.0]]), jnp.array([0.0]))
    assert int(status[0]) == NEW
    assert float(rep.fitnesses[2]) == 0.0
    np.testing.assert_array_equal(np.asarray(rep.descriptors[2]), [5.0, -1.0])


def test_add_rejects_mismatched_extras() -> None:
    rep = grid_repertoire((2, 2), 1, 0.0, 2.0, extras={"a": 0.0})
    with pytest.raises(ValueError, match="extras keys"):
        add(rep, jnp.zeros((1, 1)), jnp.zeros((1, 2)), jnp.zeros(1), {"b": jnp.zeros(1)})


def _reference_add(fit: np.ndarray, cells: np.ndarray, new_fit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Loop version of the insertion rule: best per cell, lowest index on ties, strict gain."""
    fit = fit.copy()
    status = np.zeros(len(new_fit), np.int8)
    for cell in np.unique(cells):
        members = np.flatnonzero(cells == cell)
        winner = members[np.argmax(new_fit[members])]
        if new_fit[winner] > fit[cell]:
            status[winner] = NEW if fit[cell] == -np.inf else IMPROVED
            fit[cell] = new_fit[winner]
    return fit, status


_SIDE = 3
_CENTRES = np.asarray(grid_repertoire((_SIDE, _SIDE), 1, -1.5, 1.5).centroids)
_BATCH = 8
_batch_cells = st.lists(st.integers(0, _SIDE * _SIDE - 1), min_size=_BATCH, max_size=_BATCH)
_batch_fits = st.lists(st.sampled_from([-3.0, -2.0, -1.5, -1.0, -0.5, 0.0]), min_size=_BATCH, max_size=_BATCH)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(_batch_cells, _batch_fits), min_size=1, max_size=4))
def test_add_matches_reference_never_lowers_fitness_and_never_loses_coverage(batches) -> None:
    rep = grid_repertoire((_SIDE, _SIDE), 1, -1.5, 1.5)
    reference = np.full(_SIDE * _SIDE, -np.inf, np.float32)
    for cells, fits in batches:
        cells, fits = np.asarray(cells), np.float32(fits)
        before_fit, before_filled = np.asarray(rep.fitnesses), np.asarray(is_filled(rep))
        genotypes = jnp.asarray(np.arange(_BATCH, dtype=np.float32)[:, None] / _BATCH)
        rep, status = add(rep, genotypes, jnp.asarray(_CENTRES[cells]), jnp.asarray(fits))
        reference, ref_status = _reference_add(reference, cells, fits)
        np.testing.assert_array_equal(np.asarray(rep.fitnesses), reference)
        np.testing.assert_array_equal(np.asarray(status), ref_status)
        assert np.all(np.asarray(rep.fitnesses) >= before_fit)
        assert np.all(np.asarray(is_filled(rep)) >= before_filled)


@settings(max_examples=60, deadline=None)
@given(
    cells=_batch_cells,
    fits=st.lists(st.integers(-300, 0), min_size=_BATCH, max_size=_BATCH, unique=True),
    incumbent=st.lists(st.integers(-300, 0) | st.none(), min_size=_SIDE * _SIDE, max_size=_SIDE * _SIDE),
    permutation=st.permutations(list(range(_BATCH))),
)
def test_add_does_not_depend_on_batch_order_for_distinct_fitnesses(cells, fits, incumbent, permutation) -> None:
    rep = grid_repertoire((_SIDE, _SIDE), 2, -1.5, 1.5, extras={"id": jnp.int32(0)})
    rep = rep.replace(fitnesses=jnp.asarray([-np.inf if v is None else v / 100 for v in incumbent], jnp.float32))
    genotypes = np.random.default_rng(0).uniform(size=(_BATCH, 2)).astype(np.float32)
    descriptors = _CENTRES[np.asarray(cells)]
    fits = np.float32(fits) / 100
    ids = np.arange(_BATCH, dtype=np.int32)
    out_a, status_a = add(
        rep, jnp.asarray(genotypes), jnp.asarray(descriptors), jnp.asarray(fits), {"id": jnp.asarray(ids)}
    )
    p = np.asarray(permutation)
    out_b, status_b = add(
        rep, jnp.asarray(genotypes[p]), jnp.asarray(descriptors[p]), jnp.asarray(fits[p]), {"id": jnp.asarray(ids[p])}
    )
    for a, b in zip(jax.tree.leaves(out_a), jax.tree.leaves(out_b)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(status_a)[p], np.asarray(status_b))


def test_add_compiles_once_for_repeated_shapes() -> None:
    rep = grid_repertoire((5, 5), 3, -1.5, 1.5)
    key = jax.random.key(0)
    args = lambda k: (  # noqa: E731
        jax.random.uniform(k, (16, 3)),
        jax.random.uniform(k, (16, 2), minval=-2, maxval=2),
        jax.random.normal(k, (16,)),
    )
    rep, _ = add(rep, *args(key))
    keys = list(jax.random.split(key, 5))
    batches = [args(k) for k in keys]
    with count_compiles() as compiles:
        for batch in batches:
            rep, _ = add(rep, *batch)
    assert compiles() == 0
    with count_compiles() as compiles:
        add(rep, *args(keys[0])[:2], jnp.zeros(16, jnp.int32))  # a new dtype must compile
    assert compiles() >= 1


def test_sample_parents_draws_only_filled_cells_uniformly() -> None:
    rep = grid_repertoire((4, 4), 1, 0.0, 4.0)
    cells = np.array([0, 5, 10, 15])
    rep, _ = add(rep, jnp.asarray(cells[:, None] / 100.0, jnp.float32), rep.centroids[cells], jnp.zeros(4))
    draws = np.asarray(sample_parents(rep, jax.random.key(1), 40_000))[:, 0]
    values, counts = np.unique(np.round(draws * 100).astype(int), return_counts=True)
    np.testing.assert_array_equal(values, cells)
    # 10,000 expected per cell, binomial std ~87: allow 5 std.
    assert np.all(np.abs(counts - 10_000) < 450)


def test_sample_parents_of_empty_repertoire_is_nan() -> None:
    rep = grid_repertoire((4, 4), 3, 0.0, 4.0)
    parents = sample_parents(rep, jax.random.key(0), 5)
    assert parents.shape == (5, 3)
    assert bool(jnp.all(jnp.isnan(parents)))


def _brute_novelty(filled: np.ndarray, queries: np.ndarray, k: int) -> np.ndarray:
    if len(filled) == 0:
        return np.full(len(queries), np.inf)
    dist = np.sqrt(((queries[:, None, :].astype(np.float64) - filled[None, :, :]) ** 2).sum(-1))
    return np.sort(dist, axis=1)[:, : min(k, len(filled))].mean(axis=1)


@pytest.mark.parametrize("num_entries", [0, 1, 3, 40])
@pytest.mark.parametrize("k", [1, 5, 15])
def test_novelty_matches_brute_force(num_entries: int, k: int) -> None:
    rng = np.random.default_rng(num_entries * 100 + k)
    rep = grid_repertoire((10, 10), 1, -1.5, 1.5)
    descriptors = rng.uniform(-1.5, 1.5, size=(num_entries, 2)).astype(np.float32)
    if num_entries:
        fitnesses = jnp.asarray(rng.normal(size=num_entries), jnp.float32)
        rep, _ = add(rep, jnp.zeros((num_entries, 1)), jnp.asarray(descriptors), fitnesses)
    stored = np.asarray(rep.descriptors)[np.asarray(is_filled(rep))]
    queries = rng.uniform(-2.0, 2.0, size=(7, 2)).astype(np.float32)
    queries[0] = stored[0] if len(stored) else queries[0]
    got = np.asarray(novelty(rep, jnp.asarray(queries), k))
    np.testing.assert_allclose(got, _brute_novelty(stored, queries, k), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("k", [1, 10, 50])
def test_novelty_is_exact_on_a_full_grid_of_ties(k: int) -> None:
    """Descriptors at the 2,500 cell centres, queries at centres and corners: most distances tie.

    The block shortcut of ``novelty`` must give the brute-force mean wherever the k-th nearest
    distance is shared by many cells, including cells in padded and in skipped blocks.
    """
    rep = grid_repertoire((50, 50), 1, -1.5, 1.5)
    cells = np.random.default_rng(k).permutation(2_500)[:2_400]
    rep, _ = add(rep, jnp.zeros((2_400, 1)), rep.centroids[cells], jnp.zeros(2_400))
    stored = np.asarray(rep.descriptors)[np.asarray(is_filled(rep))]
    centres = np.asarray(rep.centroids)[::37]
    queries = np.concatenate([centres, centres + 0.03, [[1.5, 1.5], [-1.5, 1.5], [0.0, 0.0], [9.0, -9.0]]]).astype(np.float32)
    got = np.asarray(novelty(rep, jnp.asarray(queries), k))
    np.testing.assert_allclose(got, _brute_novelty(stored, queries, k), rtol=1e-5, atol=1e-6)


def test_cvt_centroids_are_deterministic_and_lookup_is_nearest() -> None:
    a = cvt_repertoire(64, 2_000, 4, seed=3)
    b = cvt_repertoire(64, 2_000, 4, seed=3)
    c = cvt_repertoire(64, 2_000, 4, seed=4)
    np.testing.assert_array_equal(np.asarray(a.centroids), np.asarray(b.centroids))
    assert not np.allclose(np.asarray(a.centroids), np.asarray(c.centroids))
    centroids = np.asarray(a.centroids, np.float64)
    assert np.all(np.abs(centroids) <= 1.5) and len(np.unique(centroids, axis=0)) == 64
    points = np.random.default_rng(0).uniform(-1.5, 1.5, size=(3_000, 2)).astype(np.float32)
    got = np.asarray(cell_index(a, jnp.asarray(points)))
    dist = ((points[:, None, :].astype(np.float64) - centroids[None]) ** 2).sum(-1)
    # The matmul form may differ from brute force only on near-ties.
    best = dist.min(axis=1)
    assert np.all(dist[np.arange(len(points)), got] <= best + 1e-5)
    assert np.mean(got == dist.argmin(axis=1)) > 0.999


def test_cvt_is_a_lloyd_fixed_point_approximately() -> None:
    rep = cvt_repertoire(16, 4_000, 1, seed=0, iterations=50)
    samples = np.asarray(jax.random.uniform(jax.random.key(0), (4_000, 2), minval=-1.5, maxval=1.5))
    labels = np.asarray(nearest_centroid(jnp.asarray(samples), rep.centroids))
    means = np.stack([samples[labels == i].mean(axis=0) for i in range(16)])
    np.testing.assert_allclose(means, np.asarray(rep.centroids), atol=2e-3)


def test_cvt_out_of_bounds_uses_clipped_descriptor() -> None:
    rep = cvt_repertoire(20, 500, 1, seed=0)
    far = jnp.array([[100.0, 0.3], [-7.0, -7.0]])
    clipped = jnp.array([[1.5, 0.3], [-1.5, -1.5]])
    expected = nearest_centroid(clipped, rep.centroids)
    np.testing.assert_array_equal(np.asarray(cell_index(rep, far)), np.asarray(expected))
