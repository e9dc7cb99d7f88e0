"""QD in imagination (DA-QD): generations scored by the ensemble, on device.

From a copy of the real repertoire, imagined generations run inside one jitted
``lax.while_loop`` until ``num_added`` solutions were added (new or improved cells) or
``max_generations`` were run; no host round trip per generation. With
``setup.batch_sharding`` each generation's offspring are split over devices before the
ensemble scores them (the repertoire and the model stay whole on every device).

The optimiser is ``setup.imagination.emitter`` (static): Iso+LineDD offspring of uniformly
drawn elites (DA-QD, the default), or ``cma_emitters`` CMA-ME emitters
(:mod:`rfqd_jax.qd.cma_emitter`, vmapped over an emitter axis) whose objective is the
predicted disagreement (``cma_max_disagreement``), its negative (``cma_min_disagreement``)
or the projection of the predicted descriptor on the emitter's random direction
(``cma_random_direction``); a prediction that is not valid scores ``-inf``. The emitters
start at random elites of the real repertoire and restart at random elites of the imagined
one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
from jax.sharding import NamedSharding

from rfqd_jax.config import Config, ControllerConfig, ImaginationConfig, ModelConfig, VariationConfig
from rfqd_jax.model.imagination import Prediction, imagine
from rfqd_jax.model.model_state import ModelState
from rfqd_jax.qd import cma_emitter as cma
from rfqd_jax.qd.repertoire import AddStatus, Repertoire, add
from rfqd_jax.qd.variation import emit
from rfqd_jax.types import Array, Params, PRNGKey
from rfqd_jax.world.timing import BehaviourTiming


@dataclass(frozen=True)
class ImaginationSetup:
    """Static settings of imagined rollouts (hashable: a jit static argument)."""

    model: ModelConfig
    controller: ControllerConfig
    variation: VariationConfig
    imagination: ImaginationConfig
    ctrl_dt: float
    gait_steps: int
    batch_sharding: NamedSharding | None = None
    """How each generation's candidate batch is split over devices (None: left to jit)."""

    @classmethod
    def from_config(cls, config: Config, batch_sharding: NamedSharding | None = None) -> "ImaginationSetup":
        """Pick the relevant sections of a run config."""
        return cls(
            model=config.model,
            controller=config.controller,
            variation=config.variation,
            imagination=config.imagination,
            ctrl_dt=config.world.ctrl_dt,
            gait_steps=BehaviourTiming.from_config(config.world).gait_steps,
            batch_sharding=batch_sharding,
        )


def predict(model_state: ModelState, params: Params, start_state: Array, setup: ImaginationSetup) -> Prediction:
    """Imagined outcome of ``params`` (B, 36) from the standing state (46,)."""
    return imagine(model_state, params, start_state, setup.model, setup.controller, setup.ctrl_dt, setup.gait_steps)


def _score_and_add(
    repertoire: Repertoire, offspring: Array, model_state: ModelState, start_state: Array, setup: ImaginationSetup
) -> tuple[Repertoire, Array, Prediction]:
    """Predict offspring (B, 36) and add them; returns the repertoire, AddStatus (B,) and the prediction."""
    if setup.batch_sharding is not None:
        offspring = jax.lax.with_sharding_constraint(offspring, setup.batch_sharding)
    pred = predict(model_state, offspring, start_state, setup)
    extras = {"disagreement": pred.disagreement, "local_end_pose": pred.final_pose}
    repertoire, status = add(repertoire, offspring, pred.descriptor, pred.fitness, extras, pred.valid)
    return repertoire, status, pred


@partial(jax.jit, static_argnames="setup")
def imagined_repertoire(
    key: PRNGKey, real: Repertoire, model_state: ModelState, start_state: Array, setup: ImaginationSetup
) -> tuple[Repertoire, Array, Array]:
    """Run QD in imagination from ``real`` with the optimiser of ``setup.imagination.emitter``.

    Args:
        key: PRNG key.
        real: the real repertoire (extras ``disagreement`` (C,), ``local_end_pose`` (C, 3)).
        model_state: the trained ensemble.
        start_state: (46,) model state every imagined behaviour starts from.
        setup: static settings.

    Returns:
        The imagined repertoire (extras ``disagreement`` and ``local_end_pose`` filled with
        predictions), the number of additions () and the number of generations ().
    """
    if setup.imagination.emitter == "iso_line_dd":
        return _iso_line_dd(key, real, model_state, start_state, setup)
    return _cma_me(key, real, model_state, start_state, setup)


def _iso_line_dd(
    key: PRNGKey, real: Repertoire, model_state: ModelState, start_state: Array, setup: ImaginationSetup
) -> tuple[Repertoire, Array, Array]:
    """Iso+LineDD generations of ``batch_size`` offspring (see :func:`imagined_repertoire`)."""
    cfg = setup.imagination

    def cond(carry: tuple[Repertoire, Array, Array, PRNGKey]) -> Array:
        _, added, generations, _ = carry
        return (added < cfg.num_added) & (generations < cfg.max_generations)

    def body(carry: tuple[Repertoire, Array, Array, PRNGKey]) -> tuple[Repertoire, Array, Array, PRNGKey]:
        repertoire, added, generations, k = carry
        k, sub = jax.random.split(k)
        offspring = emit(sub, repertoire, cfg.batch_size, setup.variation)
        repertoire, status, _ = _score_and_add(repertoire, offspring, model_state, start_state, setup)
        return repertoire, added + jnp.sum(status != AddStatus.NOT_ADDED), generations + 1, k

    init = (real, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), key)
    repertoire, added, generations, _ = jax.lax.while_loop(cond, body, init)
    return repertoire, added, generations


def emitter_objective(emitter: str, states: cma.CMAState, pred: Prediction) -> Array:
    """Objective (E, lambda) to maximise of predictions of E x lambda samples (batch axis flattened).

    Args:
        emitter: one of the ``cma_*`` choices of ``ImaginationConfig.emitter``.
        states: the E emitters (leading axis E) that drew the samples.
        pred: the prediction of the E * lambda samples, emitter-major.

    Returns:
        (E, lambda) objective values; ``-inf`` where the prediction is not valid.
    """
    num_emitters = states.mean.shape[0]
    if emitter == "cma_max_disagreement":
        value = pred.disagreement
    elif emitter == "cma_min_disagreement":
        value = -pred.disagreement
    elif emitter == "cma_random_direction":
        descriptors = pred.descriptor.reshape(num_emitters, -1, pred.descriptor.shape[-1])
        value = jax.vmap(cma.direction_objective)(states, descriptors).reshape(-1)
    else:
        raise ValueError(f"unknown CMA emitter {emitter!r}")
    value = jnp.where(pred.valid & jnp.isfinite(value), value, -jnp.inf)
    return value.reshape(num_emitters, -1)


# (imagined repertoire, E emitter states, additions (), generations (), key)
_CMACarry = tuple[Repertoire, cma.CMAState, Array, Array, PRNGKey]


def _cma_me(
    key: PRNGKey, real: Repertoire, model_state: ModelState, start_state: Array, setup: ImaginationSetup
) -> tuple[Repertoire, Array, Array]:
    """CMA-ME generations of ``cma_emitters`` x ``cma_population`` samples (see :func:`imagined_repertoire`)."""
    cfg = setup.imagination
    num_emitters, genotype_dim = cfg.cma_emitters, real.genotypes.shape[1]
    hp = cma.cma_hyperparameters(genotype_dim, cfg.cma_population, cfg.cma_sigma0)
    init_key, loop_key = jax.random.split(key)
    states = jax.vmap(cma.init, in_axes=(0, None, None))(jax.random.split(init_key, num_emitters), real, hp)

    def cond(carry: _CMACarry) -> Array:
        _, _, added, generations, _ = carry
        return (added < cfg.num_added) & (generations < cfg.max_generations)

    def body(carry: _CMACarry) -> _CMACarry:
        repertoire, states, added, generations, k = carry
        k, ask_key, tell_key = jax.random.split(k, 3)
        samples = jax.vmap(cma.ask)(states, jax.random.split(ask_key, num_emitters))  # (E, lambda, G)
        offspring = cma.to_genotypes(samples.reshape(-1, genotype_dim))
        repertoire, status, pred = _score_and_add(repertoire, offspring, model_state, start_state, setup)
        objective = emitter_objective(cfg.emitter, states, pred)
        tell = jax.vmap(cma.tell, in_axes=(0, 0, 0, 0, None, 0))
        status = status.reshape(num_emitters, -1)
        states = tell(states, samples, objective, status, repertoire, jax.random.split(tell_key, num_emitters))
        return repertoire, states, added + jnp.sum(status != AddStatus.NOT_ADDED), generations + 1, k

    init = (real, states, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), loop_key)
    repertoire, _, added, generations, _ = jax.lax.while_loop(cond, body, init)
    return repertoire, added, generations
