"""The CMA-ME emitter: E CMA-ES search distributions (:mod:`rfqd_jax.qd.cma_es`) over the archive.

Each generation every distribution draws lambda samples (``E * lambda`` genotypes, emitter
major); after the archive took them, each ranks its own samples by CMA-ME's order
(:func:`~rfqd_jax.qd.cma_es.rank`) under the emitter's **objective** and updates, or
restarts at a random elite. The objective maps one distribution's samples' scores to lambda
values to maximise; an invalid or non-finite value counts as ``-inf``:

* :class:`FitnessObjective`: the fitness (CMA-ME's improvement emitter ranking by fitness);
* :class:`ExtraObjective`: one of the scores' extras, maximised or minimised (in imagination
  the ensemble's disagreement: the max / min disagreement emitters);
* :class:`DirectionObjective`: the descriptor's displacement from the start elite along the
  distribution's random direction (CMA-ME's random-direction emitter).

Random draws: the state's key is split three ways per generation, ``key, ask, tell =
split(key, 3)``, ``ask`` split E ways for the samples, ``tell`` E ways for the restarts; at
:meth:`CMAMEEmitter.init` ``start, key = split(key)``, ``start`` split E ways for the start
elites and directions. The samples are evaluated clipped to [0, 1] and updated unclipped
(:mod:`rfqd_jax.qd.cma_es`), so the state keeps them from :meth:`~CMAMEEmitter.emit` to
:meth:`~CMAMEEmitter.state_update`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import jax
import jax.numpy as jnp
from flax import struct

from rfqd_jax.qd import cma_es
from rfqd_jax.qd.cma_hyperparameters import cma_hyperparameters
from rfqd_jax.qd.emitter import Scores
from rfqd_jax.qd.repertoire import Repertoire
from rfqd_jax.types import Array, PRNGKey


class Objective(Protocol):
    """One distribution's objective: ``(state, scores of its lambda samples) -> (lambda,)`` values to maximise."""

    def __call__(self, state: cma_es.CMAState, scores: Scores) -> Array: ...


@dataclass(frozen=True)
class FitnessObjective:
    """The samples' fitnesses."""

    def __call__(self, state: cma_es.CMAState, scores: Scores) -> Array:
        return scores.fitnesses


@dataclass(frozen=True)
class ExtraObjective:
    """The extra ``name`` of the samples' scores (lambda,), maximised, or minimised if not ``maximise``."""

    name: str
    maximise: bool = True

    def __call__(self, state: cma_es.CMAState, scores: Scores) -> Array:
        value = scores.extras[self.name]
        return value if self.maximise else -value


@dataclass(frozen=True)
class DirectionObjective:
    """(descriptor - anchor) . direction (:func:`~rfqd_jax.qd.cma_es.direction_objective`)."""

    def __call__(self, state: cma_es.CMAState, scores: Scores) -> Array:
        return cma_es.direction_objective(state, scores.descriptors)


class CMAMEState(struct.PyTreeNode):
    """E search distributions and what one generation carries from emit to update.

    Attributes:
        emitters: the E :class:`~rfqd_jax.qd.cma_es.CMAState` (leading axis E).
        key: PRNG key of the next generation.
        samples: (E, lambda, G) unclipped samples of the last :meth:`CMAMEEmitter.emit`.
        update_key: PRNG key of the restarts of the last generation's update.
    """

    emitters: cma_es.CMAState
    key: PRNGKey
    samples: Array
    update_key: PRNGKey


def objective_values(objective: Objective, emitters: cma_es.CMAState, scores: Scores) -> Array:
    """(E, lambda) objective of E x lambda scored samples (batch axis emitter major); ``-inf``
    where the sample is not valid or the value is not finite."""
    num_emitters = emitters.mean.shape[0]
    per_emitter = jax.tree_util.tree_map(lambda x: x.reshape(num_emitters, -1, *x.shape[1:]), scores)
    value = jax.vmap(objective)(emitters, per_emitter)
    return jnp.where(per_emitter.valid & jnp.isfinite(value), value, -jnp.inf)


@dataclass(frozen=True)
class CMAMEEmitter:
    """:class:`~rfqd_jax.qd.emitter.Emitter` of ``num_emitters`` CMA-ME distributions of ``population`` samples.

    Attributes:
        num_emitters: E.
        population: lambda (>= 2), samples per distribution and generation.
        sigma0: step size at every (re)start.
        objective: what each distribution maximises.
    """

    num_emitters: int = 4
    population: int = 50
    sigma0: float = 0.01
    objective: Objective = FitnessObjective()

    @property
    def batch_size(self) -> int:
        """B = E * lambda."""
        return self.num_emitters * self.population

    def init(self, key: PRNGKey, repertoire: Repertoire) -> CMAMEState:
        """E distributions at uniformly random elites of ``repertoire`` (NaN if it is empty)."""
        start, key = jax.random.split(key)
        genotype_dim = repertoire.genotypes.shape[1]
        hp = cma_hyperparameters(genotype_dim, self.population, self.sigma0)
        emitters = jax.vmap(cma_es.init, in_axes=(0, None, None))(jax.random.split(start, self.num_emitters), repertoire, hp)
        samples = jnp.zeros((self.num_emitters, self.population, genotype_dim), jnp.float32)
        return CMAMEState(emitters=emitters, key=key, samples=samples, update_key=key)

    def emit(self, repertoire: Repertoire, state: CMAMEState) -> tuple[Array, CMAMEState]:
        """(E * lambda, G) genotypes (the samples clipped to [0, 1]), emitter major."""
        key, ask_key, update_key = jax.random.split(state.key, 3)
        samples = jax.vmap(cma_es.ask)(state.emitters, jax.random.split(ask_key, self.num_emitters))
        genotypes = cma_es.to_genotypes(samples.reshape(-1, samples.shape[-1]))
        return genotypes, state.replace(key=key, samples=samples, update_key=update_key)

    def state_update(
        self, state: CMAMEState, repertoire: Repertoire, genotypes: Array, scores: Scores, status: Array
    ) -> CMAMEState:
        """Each distribution ranked on its own samples, updated, or restarted where nothing was added."""
        objective = objective_values(self.objective, state.emitters, scores)
        tell = jax.vmap(cma_es.tell, in_axes=(0, 0, 0, 0, None, 0))
        keys = jax.random.split(state.update_key, self.num_emitters)
        emitters = tell(state.emitters, state.samples, objective, status.reshape(self.num_emitters, -1), repertoire, keys)
        return state.replace(emitters=emitters)
