"""One CMA-ME search distribution (cma_es): CMA-ES convergence on pure objectives, sampling, ranking and restarts."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.qd import cma_es as cma
from rfqd_jax.qd.cma_hyperparameters import cma_hyperparameters
from rfqd_jax.qd.repertoire import AddStatus, Repertoire, add, grid_repertoire

N, POP = 36, 50
HP = cma_hyperparameters(N, POP, 0.3)
ALL_NEW = jnp.full((POP,), AddStatus.NEW, jnp.int8)
NONE_ADDED = jnp.full((POP,), AddStatus.NOT_ADDED, jnp.int8)


def minimise(f: Callable[[jax.Array], jax.Array], generations: int, seeds: int) -> cma.CMAState:
    """Plain CMA-ES (every sample 'added', no archive) minimising f from 0.5 * 1 with sigma 0.3, per seed."""

    def one(key: jax.Array) -> cma.CMAState:
        state = cma.new_state(jnp.full((N,), 0.5), jnp.zeros(2), jnp.array([1.0, 0.0]), HP)

        def generation(i: int, s: cma.CMAState) -> cma.CMAState:
            x = cma.ask(s, jax.random.fold_in(key, i))
            return cma.update(s, x, cma.rank(-f(x), ALL_NEW))

        return jax.lax.fori_loop(0, generations, generation, state)

    return jax.jit(jax.vmap(one))(jax.random.split(jax.random.key(0), seeds))


def test_sphere_converges() -> None:
    def sphere(x: jax.Array) -> jax.Array:
        return jnp.sum(x * x, axis=-1)

    states = minimise(sphere, 200, 3)
    # From f = 9 to below 1e-8 in 200 generations (10,000 evaluations); measured ~3e-10.
    assert np.all(np.asarray(sphere(states.mean)) < 1e-8)
    assert np.all(np.asarray(states.sigma) < 1e-3)


def rotated_ellipsoid() -> tuple[Callable[[jax.Array], jax.Array], np.ndarray]:
    """A rotated ellipsoid f(x) (..., N) -> (...) with its minimum 0 at 0.3 * 1, and its (N, N) Hessian."""
    rotation = np.linalg.qr(np.random.default_rng(0).normal(size=(N, N)))[0]
    scales = 1e4 ** (np.arange(N) / (N - 1) / 2)  # Hessian condition number 1e4
    hessian = rotation @ np.diag(scales**2) @ rotation.T
    rot, sc = jnp.asarray(rotation, jnp.float32), jnp.asarray(scales, jnp.float32)

    def ellipsoid(x: jax.Array) -> jax.Array:
        # Full float32 matmul: at the GPU's default (TF32) precision f itself is off by ~1e-8.
        return jnp.sum((jnp.matmul(x - 0.3, rot, precision=jax.lax.Precision.HIGHEST) * sc) ** 2, axis=-1)

    return ellipsoid, hessian


def test_rotated_ellipsoid_converges_and_learns_the_inverse_hessian() -> None:
    ellipsoid, hessian = rotated_ellipsoid()
    states = minimise(ellipsoid, 900, 2)
    assert np.all(np.asarray(ellipsoid(states.mean)) < 1e-8)  # measured ~2e-11
    for cov in np.asarray(states.cov, np.float64):
        values, vectors = np.linalg.eigh(cov)
        root = vectors @ np.diag(np.sqrt(values)) @ vectors.T
        whitened = np.linalg.eigvalsh(root @ hessian @ root)
        # C ~ H^-1: the problem seen through C is nearly spherical (measured ~20, not 1e4).
        assert whitened.max() / whitened.min() < 100


def test_ask_samples_the_distribution() -> None:
    rng = np.random.default_rng(1)
    vectors = np.linalg.qr(rng.normal(size=(N, N)))[0]
    axes = rng.uniform(0.2, 2.0, N)
    state = cma.new_state(jnp.full((N,), 0.4), jnp.zeros(2), jnp.array([1.0, 0.0]), HP).replace(
        sigma=jnp.asarray(0.05, jnp.float32),
        eigvecs=jnp.asarray(vectors, jnp.float32),
        axes=jnp.asarray(axes, jnp.float32),
    )
    keys = jax.random.split(jax.random.key(2), 800)
    x = np.asarray(jax.vmap(cma.ask, in_axes=(None, 0))(state, keys), np.float64).reshape(-1, N)
    cov = 0.05**2 * vectors @ np.diag(axes**2) @ vectors.T
    # 40,000 samples: standard errors ~ sqrt(cov_ii / n) for the mean, sqrt(cov_ii cov_jj / n) for C.
    assert np.all(np.abs(x.mean(axis=0) - 0.4) < 5 * np.sqrt(np.diag(cov) / len(x)))
    tolerance = 5 * np.sqrt(np.outer(np.diag(cov), np.diag(cov)) / len(x))
    assert np.all(np.abs(np.cov(x, rowvar=False) - cov) < tolerance)
    assert np.all(np.asarray(cma.to_genotypes(jnp.asarray(x))) >= 0.0)


def test_rank_puts_added_solutions_first() -> None:
    objective = jnp.array([5.0, 1.0, 3.0, 4.0, jnp.nan, 2.0])
    status = jnp.array([0, 2, 0, 1, 2, 0], jnp.int8)
    np.testing.assert_array_equal(np.asarray(cma.rank(objective, status)), [3, 1, 4, 0, 2, 5])


def archive_of_three() -> Repertoire:
    rep = grid_repertoire((4, 4), N, -1.0, 1.0)
    genotypes = jnp.asarray(np.random.default_rng(3).uniform(size=(3, N)), jnp.float32)
    descriptors = jnp.array([[-0.9, -0.9], [0.1, 0.6], [0.9, 0.2]])
    rep, _ = add(rep, genotypes, descriptors, jnp.zeros(3))
    return rep


def test_tell_recombines_the_added_solutions_first() -> None:
    rep = archive_of_three()
    state = cma.init(jax.random.key(4), rep, HP)
    x = cma.ask(state, jax.random.key(5))
    objective = jnp.arange(POP, dtype=jnp.float32)  # without the archive, the last samples would win
    status = jnp.zeros((POP,), jnp.int8).at[:10].set(AddStatus.NEW)  # the 10 first were added
    told = cma.tell(state, x, objective, status, rep, jax.random.key(6))
    # The new mean is sum_i w_i x_(i): added samples 9, 8, ..., 0, then the others from 49 down.
    parents = np.r_[np.arange(9, -1, -1), np.arange(POP - 1, 9, -1)][: HP.mu]
    expected = np.asarray(HP.weights) @ np.asarray(x, np.float64)[parents]
    np.testing.assert_allclose(np.asarray(told.mean), expected, atol=1e-5)
    assert int(told.restarts) == 0 and int(told.generation) == 1


def test_restart_at_a_random_elite_when_nothing_is_added() -> None:
    rep = archive_of_three()
    state = cma.init(jax.random.key(7), rep, HP)
    x = cma.ask(state, jax.random.key(8))
    stepped = cma.tell(state, x, -jnp.sum(x * x, -1), ALL_NEW, rep, jax.random.key(9))

    def restarted(key: jax.Array) -> cma.CMAState:
        return cma.tell(stepped, x, jnp.zeros(POP), NONE_ADDED, rep, key)

    fresh = jax.vmap(restarted)(jax.random.split(jax.random.key(10), 3000))
    elite = np.argmin(np.abs(np.asarray(fresh.mean)[:, None, :] - np.asarray(rep.genotypes)[None]).sum(-1), axis=1)
    filled = np.flatnonzero(np.isfinite(np.asarray(rep.fitnesses)))
    np.testing.assert_array_equal(np.asarray(fresh.mean), np.asarray(rep.genotypes)[elite])
    np.testing.assert_array_equal(np.asarray(fresh.anchor), np.asarray(rep.descriptors)[elite])
    counts = np.bincount(elite, minlength=rep.num_cells)[filled]
    assert set(np.unique(elite)) == set(filled) and np.all(np.abs(counts - 1000) < 100)  # uniform, 3 sigma ~ 78
    np.testing.assert_allclose(np.linalg.norm(np.asarray(fresh.direction), axis=1), 1.0, atol=1e-6)
    assert np.std(np.asarray(fresh.direction)[:, 0]) > 0.5  # a new direction each restart
    np.testing.assert_array_equal(np.asarray(fresh.sigma), np.float32(HP.sigma0))
    np.testing.assert_array_equal(np.asarray(fresh.cov[0]), np.eye(N))
    assert np.all(np.asarray(fresh.generation) == 0) and np.all(np.asarray(fresh.restarts) == 1)
    assert np.all(np.asarray(fresh.p_sigma) == 0) and np.all(np.asarray(fresh.p_c) == 0)


def test_restart_when_the_distribution_degenerates() -> None:
    rep = archive_of_three()
    state = cma.init(jax.random.key(11), rep, HP)
    collapsed = state.replace(sigma=jnp.asarray(1e-9, jnp.float32))
    x = cma.ask(collapsed, jax.random.key(12))
    told = cma.tell(collapsed, x, jnp.zeros(POP), ALL_NEW, rep, jax.random.key(13))
    assert int(told.restarts) == 1 and float(told.sigma) == np.float32(HP.sigma0)
    flat = state.replace(axes=state.axes.at[0].set(1e-4))  # condition number 1e8 > 1e7
    assert bool(cma.degenerate(flat)) and not bool(cma.degenerate(state))
    assert bool(cma.degenerate(state.replace(mean=state.mean.at[0].set(jnp.nan))))


def test_random_direction_emitter_climbs_along_its_direction() -> None:
    # Linear descriptor map d(g) = (g - 0.5) A over the unit box; all fitnesses equal, so only new cells count.
    # Cells of 0.015, a third of the sample cloud's spread in descriptor space (~0.05), so every
    # generation of the climb finds new cells. With 50 x 50 cells a generation could add none and
    # restart the emitter as early as generation 1, depending on how the CPU rounds (seed 2 did on
    # an AVX-512 machine, not on the earlier ones); with 200 x 200, 24 seeds x descriptor maps ran
    # 40 generations each without a restart.
    a = jnp.asarray(np.random.default_rng(0).normal(size=(N, 2)) * 0.083, jnp.float32)
    rep = grid_repertoire((200, 200), N, -1.5, 1.5)
    rep, _ = add(rep, jnp.full((1, N), 0.5), jnp.zeros((1, 2)), jnp.zeros(1))
    hp = cma_hyperparameters(N, POP, 0.1)

    @jax.jit
    def generation(state: cma.CMAState, rep: Repertoire, key: jax.Array) -> tuple[cma.CMAState, Repertoire, jax.Array]:
        ask_key, tell_key = jax.random.split(key)
        x = cma.ask(state, ask_key)
        descriptors = (cma.to_genotypes(x) - 0.5) @ a
        rep, status = add(rep, cma.to_genotypes(x), descriptors, jnp.zeros(POP))
        objective = cma.direction_objective(state, descriptors)
        return cma.tell(state, x, objective, status, rep, tell_key), rep, jnp.max(objective)

    for seed in range(3):
        state = cma.init(jax.random.key(seed), rep, hp)
        box_max = 0.5 * float(jnp.sum(jnp.abs(a @ state.direction)))  # best projection over [0, 1]^36
        archive, best = rep, []
        for i in range(25):
            state, archive, value = generation(state, archive, jax.random.key(100 * seed + i))
            best.append(float(value))
        # No restart, and the projection climbed from ~0.1 of the box's maximum (one sample cloud;
        # measured 0.07-0.12) to over 80 % of it (measured 0.91-0.99).
        assert int(state.restarts) == 0
        assert best[0] < 0.15 * box_max and best[-1] > 0.8 * box_max
        assert best[12] > 2 * best[0]
