"""One CMA-ME search distribution (Fontaine et al. 2020): a pure-JAX CMA-ES around archive elites.

The optimiser is the standard (mu/mu_w, lambda)-CMA-ES of Hansen's tutorial ("The CMA
Evolution Strategy: A Tutorial", 2016, default strategy parameters) with a full covariance,
cumulative step-size adaptation, a rank-one update through the evolution path ``p_c`` (with
the ``h_sigma`` stall) and a rank-mu update; mu = lambda // 2 parents with positive
log-linear weights. It MAXIMISES the objective values it is told.

CMA-ME on top of it:

* ranking (:func:`rank`): solutions that the archive took (``AddStatus`` NEW or IMPROVED)
  come first, ordered by the objective, then the others, ordered by the objective; the top mu
  of that order are the parents (pyribs' two-stage ranking with the "mu" selection rule);
* restart (:func:`tell`): when no sample of a generation was added, or the distribution
  degenerates (:func:`degenerate`), the emitter starts afresh from a uniformly random elite of
  the archive with ``sigma0``, ``C = I``, zero paths and a newly drawn direction;
* random-direction emitters (:func:`direction_objective`): the objective is the projection of
  the descriptor's displacement from the start elite's descriptor (the ``anchor``) onto a unit
  ``direction`` in descriptor space, drawn uniformly at every (re)start.

Box constraint. Genotypes live in [0, 1]. :func:`ask` returns UNCLIPPED samples
x ~ N(m, sigma^2 C); they are evaluated at :func:`to_genotypes` (x) = clip(x, 0, 1), and
:func:`tell` updates with the unclipped x (Baldwinian repair: the clipped point's value is
credited to its sample). So every y = (x - m) / sigma in the update is an exact draw of
N(0, C) and the path-length control stays unbiased. Outside the box the objective is flat
along the clipped coordinates: those coordinates random-walk while the others are ranked.
If the mean leaves the box far enough, the samples clip to (nearly) one point, soon nothing is
added, and the emitter restarts inside the box.

Arithmetic is float32 (jax's default; matmuls at full float32 on a GPU too, see
:func:`_matmul`), so the degeneracy limits are float32-sized: a
covariance condition number above ``1e7`` (about 1 / float32 epsilon: smaller eigenvalues are
rounding noise of the eigendecomposition), a spread ``sigma * max axis`` below ``1e-8``
(below the spacing of float32 numbers in [0.5, 1]), or any non-finite entry.

Every function works on ONE search distribution; :class:`~rfqd_jax.qd.cma_me_emitter.CMAMEEmitter`
runs several under ``jax.vmap`` (an emitter axis on the state and on the samples, the archive
broadcast) as an :class:`~rfqd_jax.qd.emitter.Emitter`.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
from flax import struct

from rfqd_jax.qd.cma_hyperparameters import CMAHyperparameters
from rfqd_jax.qd.repertoire import AddStatus, Repertoire, is_filled
from rfqd_jax.types import Array, PRNGKey

MAX_CONDITION = 1e7
MIN_SPREAD = 1e-8


def _matmul(a: Array, b: Array) -> Array:
    """``a @ b`` at full float32 on every backend.

    A GPU's default matmul precision (TF32, ~1e-3 relative) mixes the long axes of an
    ill-conditioned C into its short ones when sampling and updating, so the search stalls
    above the optimum (f ~ 3e-8 instead of ~1e-11 on the rotated-ellipsoid test, measured on
    an H100). The operands here are at most lambda x n with n = 36: full precision costs nothing.
    """
    return jnp.matmul(a, b, precision=jax.lax.Precision.HIGHEST)


class CMAState(struct.PyTreeNode):
    """One emitter: a CMA-ES search distribution N(mean, sigma^2 C) and its CMA-ME bookkeeping.

    Attributes:
        mean: (n,) distribution mean (may leave [0, 1], see the module docstring).
        sigma: () step size.
        cov: (n, n) covariance C.
        eigvecs: (n, n) B, orthonormal eigenvectors of C (columns).
        axes: (n,) D, square roots of the eigenvalues of C (C = B diag(D^2) B^T).
        p_sigma: (n,) step-size evolution path.
        p_c: (n,) rank-one evolution path.
        generation: () int32 updates since the last (re)start.
        anchor: (d,) descriptor of the elite the emitter (re)started from.
        direction: (d,) unit direction in descriptor space (random-direction objective).
        restarts: () int32 restarts so far (the initial start not counted).
        hp: the strategy parameters (static).
    """

    mean: Array
    sigma: Array
    cov: Array
    eigvecs: Array
    axes: Array
    p_sigma: Array
    p_c: Array
    generation: Array
    anchor: Array
    direction: Array
    restarts: Array
    hp: CMAHyperparameters = struct.field(pytree_node=False)


def new_state(
    mean: Array, anchor: Array, direction: Array, hp: CMAHyperparameters, restarts: Array | int = 0
) -> CMAState:
    """A fresh distribution N(mean, sigma0^2 I) with zero paths.

    Args:
        mean: (n,) start point.
        anchor: (d,) its descriptor.
        direction: (d,) unit direction in descriptor space.
        hp: strategy parameters.
        restarts: restart count to carry.
    """
    n = hp.dim
    return CMAState(
        mean=mean.astype(jnp.float32),
        sigma=jnp.asarray(hp.sigma0, jnp.float32),
        cov=jnp.eye(n, dtype=jnp.float32),
        eigvecs=jnp.eye(n, dtype=jnp.float32),
        axes=jnp.ones((n,), jnp.float32),
        p_sigma=jnp.zeros((n,), jnp.float32),
        p_c=jnp.zeros((n,), jnp.float32),
        generation=jnp.zeros((), jnp.int32),
        anchor=anchor.astype(jnp.float32),
        direction=direction.astype(jnp.float32),
        restarts=jnp.asarray(restarts, jnp.int32),
        hp=hp,
    )


@partial(jax.jit, static_argnames="hp")
def init(key: PRNGKey, repertoire: Repertoire, hp: CMAHyperparameters, restarts: Array | int = 0) -> CMAState:
    """Start at a uniformly random elite of ``repertoire``, with a uniformly random direction.

    Args:
        key: PRNG key.
        repertoire: the archive; if it is empty the mean and anchor are NaN (so every sample
            is NaN, which :func:`~rfqd_jax.qd.repertoire.add` never accepts).
        hp: strategy parameters (``hp.dim`` must be the archive's genotype dimension).
        restarts: restart count to carry.

    Returns:
        The fresh emitter state.
    """
    elite_key, direction_key = jax.random.split(key)
    filled = is_filled(repertoire)
    cell = jax.random.categorical(elite_key, jnp.where(filled, 0.0, -jnp.inf))
    any_elite = jnp.any(filled)
    mean = jnp.where(any_elite, repertoire.genotypes[cell], jnp.nan)
    anchor = jnp.where(any_elite, repertoire.descriptors[cell], jnp.nan)
    direction = jax.random.normal(direction_key, (repertoire.descriptors.shape[1],), jnp.float32)
    return new_state(mean, anchor, direction / jnp.linalg.norm(direction), hp, restarts)


@jax.jit
def ask(state: CMAState, key: PRNGKey) -> Array:
    """lambda samples (lambda, n) of N(mean, sigma^2 C), NOT clipped (see :func:`to_genotypes`)."""
    z = jax.random.normal(key, (state.hp.population, state.hp.dim), jnp.float32)
    return state.mean + state.sigma * _matmul(z * state.axes, state.eigvecs.T)


def to_genotypes(samples: Array) -> Array:
    """The genotypes (..., n) at which samples (..., n) are evaluated: clipped to [0, 1]."""
    return jnp.clip(samples, 0.0, 1.0)


def direction_objective(state: CMAState, descriptors: Array) -> Array:
    """Random-direction objective (B,): (descriptor - anchor) . direction, for descriptors (B, d)."""
    return _matmul(descriptors - state.anchor, state.direction)


def rank(objective: Array, add_status: Array) -> Array:
    """CMA-ME order of a generation, best first.

    Args:
        objective: (lambda,) values to maximise; NaN counts as -inf.
        add_status: (lambda,) :class:`~rfqd_jax.qd.repertoire.AddStatus` of each sample.

    Returns:
        (lambda,) int32 sample indices: added samples (NEW or IMPROVED) by decreasing
        objective, then the others by decreasing objective.
    """
    value = jnp.where(jnp.isnan(objective), -jnp.inf, objective)
    added = add_status != AddStatus.NOT_ADDED
    # lexsort: the last key is the primary one; ascending, so negate both for "best first".
    return jnp.lexsort((-value, ~added)).astype(jnp.int32)


def _eigen(cov: Array) -> tuple[Array, Array]:
    """B (n, n) and D (n,) of a covariance; a non-finite one is decomposed as I (it restarts anyway)."""
    finite = jnp.all(jnp.isfinite(cov))
    values, vectors = jnp.linalg.eigh(jnp.where(finite, cov, jnp.eye(cov.shape[0], dtype=cov.dtype)))
    return vectors, jnp.sqrt(jnp.maximum(values, 0.0))


@jax.jit
def update(state: CMAState, samples: Array, order: Array) -> CMAState:
    """One CMA-ES update from a ranked generation (the tutorial's algorithm summary, positive weights).

    Args:
        state: the distribution the samples were drawn from.
        samples: (lambda, n) unclipped samples of :func:`ask`.
        order: (lambda,) sample indices, best first (e.g. from :func:`rank`).

    Returns:
        The updated distribution; ``generation`` incremented, CMA-ME fields unchanged.
    """
    hp = state.hp
    weights = jnp.asarray(hp.weights, jnp.float32)
    y = (samples[order[: hp.mu]] - state.mean) / state.sigma  # (mu, n), draws of N(0, C)
    y_w = _matmul(weights, y)
    mean = state.mean + state.sigma * y_w

    whitened = _matmul(state.eigvecs, _matmul(state.eigvecs.T, y_w) / state.axes)  # C^{-1/2} y_w
    p_sigma = (1 - hp.c_sigma) * state.p_sigma + math.sqrt(hp.c_sigma * (2 - hp.c_sigma) * hp.mu_eff) * whitened
    p_sigma_norm = jnp.linalg.norm(p_sigma)
    sigma = state.sigma * jnp.exp(hp.c_sigma / hp.d_sigma * (p_sigma_norm / hp.chi_n - 1))

    generation = state.generation + 1
    bias = jnp.sqrt(1 - (1 - hp.c_sigma) ** (2 * generation.astype(jnp.float32)))
    h_sigma = (p_sigma_norm / bias < (1.4 + 2 / (hp.dim + 1)) * hp.chi_n).astype(jnp.float32)
    p_c = (1 - hp.c_c) * state.p_c + h_sigma * math.sqrt(hp.c_c * (2 - hp.c_c) * hp.mu_eff) * y_w

    stall = (1 - h_sigma) * hp.c_c * (2 - hp.c_c)
    rank_one = jnp.outer(p_c, p_c)
    rank_mu = _matmul((y * weights[:, None]).T, y)
    cov = (1 + hp.c_1 * stall - hp.c_1 - hp.c_mu) * state.cov + hp.c_1 * rank_one + hp.c_mu * rank_mu
    cov = 0.5 * (cov + cov.T)
    eigvecs, axes = _eigen(cov)
    return state.replace(
        mean=mean, sigma=sigma, cov=cov, eigvecs=eigvecs, axes=axes, p_sigma=p_sigma, p_c=p_c, generation=generation
    )


def degenerate(state: CMAState) -> Array:
    """() bool: non-finite, ill-conditioned (> MAX_CONDITION) or collapsed (< MIN_SPREAD) distribution."""
    finite = (
        jnp.all(jnp.isfinite(state.mean))
        & jnp.isfinite(state.sigma)
        & jnp.all(jnp.isfinite(state.cov))
        & jnp.all(jnp.isfinite(state.p_c))
    )
    longest, shortest = jnp.max(state.axes), jnp.min(state.axes)
    ill_conditioned = longest**2 > MAX_CONDITION * shortest**2
    collapsed = state.sigma * longest < MIN_SPREAD
    return ~finite | ill_conditioned | collapsed


@jax.jit
def tell(
    state: CMAState,
    samples: Array,
    objective: Array,
    add_status: Array,
    repertoire: Repertoire,
    key: PRNGKey,
) -> CMAState:
    """CMA-ME step: rank, update, and restart from a random elite when due.

    Args:
        state: the emitter that drew ``samples``.
        samples: (lambda, n) unclipped samples of :func:`ask`.
        objective: (lambda,) objective of each sample's clipped genotype (maximised).
        add_status: (lambda,) what the archive did with each sample.
        repertoire: the archive AFTER adding the samples (restart elites come from it).
        key: PRNG key of a restart.

    Returns:
        The updated state, or a fresh one at a random elite (``restarts`` + 1) if no sample was
        added or the update degenerated.
    """
    updated = update(state, samples, rank(objective, add_status))
    restart = ~jnp.any(add_status != AddStatus.NOT_ADDED) | degenerate(updated)
    return jax.lax.cond(restart, lambda: init(key, repertoire, state.hp, state.restarts + 1), lambda: updated)
