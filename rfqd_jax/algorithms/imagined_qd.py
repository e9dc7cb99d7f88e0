"""QD in imagination (DA-QD): the QD core's MAP-Elites loop scored by the ensemble, on device.

From a copy of the real repertoire, :func:`rfqd_jax.qd.map_elites.run_until` runs imagined
generations inside one jitted ``lax.while_loop`` until ``num_added`` solutions were added
(new or improved cells) or ``max_generations`` were run; no host round trip per generation.
Its scoring function is the ensemble's prediction (:func:`scoring_fn`); with
``setup.batch_sharding`` each generation's batch is split over devices before the ensemble
scores it (the repertoire and the model stay whole on every device).

The emitter is ``setup.emitter`` (static), built from ``imagination.emitter`` by
:func:`rfqd_jax.algorithms.qd_params.imagination_emitter`: Iso+LineDD offspring of uniformly
drawn elites (DA-QD, the default), or CMA-ME distributions (:mod:`rfqd_jax.qd.cma_me_emitter`)
that maximise the predicted disagreement, its negative or the move along a random direction
in descriptor space; a prediction that is not valid scores ``-inf``. They start at random
elites of the real repertoire and restart at random elites of the imagined one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
from jax.sharding import NamedSharding

from rfqd_jax.algorithms.qd_params import imagination_emitter
from rfqd_jax.config import Config, ControllerConfig, ModelConfig
from rfqd_jax.model.imagination import Prediction, imagine
from rfqd_jax.model.model_state import ModelState
from rfqd_jax.qd import map_elites
from rfqd_jax.qd.emitter import Emitter, ScoringFn
from rfqd_jax.qd.repertoire import Extras, Repertoire
from rfqd_jax.types import Array, Params, PRNGKey
from rfqd_jax.world.timing import BehaviourTiming


@dataclass(frozen=True)
class ImaginationSetup:
    """Static settings of QD in imagination (hashable: a jit static argument).

    Attributes:
        model: the ensemble's settings.
        controller: the gait controller's settings.
        ctrl_dt: control period (s).
        gait_steps: control steps of one imagined behaviour.
        emitter: the QD core emitter of the imagined generations.
        num_added: additions that end the imagination.
        max_generations: generations that end it if the additions do not.
        batch_sharding: how each generation's batch is split over devices (None: left to jit).
    """

    model: ModelConfig
    controller: ControllerConfig
    ctrl_dt: float
    gait_steps: int
    emitter: Emitter
    num_added: int
    max_generations: int
    batch_sharding: NamedSharding | None = None

    @classmethod
    def from_config(cls, config: Config, batch_sharding: NamedSharding | None = None) -> "ImaginationSetup":
        """Pick the relevant sections of a run config."""
        return cls(
            model=config.model,
            controller=config.controller,
            ctrl_dt=config.world.ctrl_dt,
            gait_steps=BehaviourTiming.from_config(config.world).gait_steps,
            emitter=imagination_emitter(config.imagination, config.variation),
            num_added=config.imagination.num_added,
            max_generations=config.imagination.max_generations,
            batch_sharding=batch_sharding,
        )


def predict(
    model_state: ModelState, params: Params, start_state: Array, setup: ImaginationSetup, with_variance: bool = False
) -> Prediction:
    """Imagined outcome of ``params`` (B, 36) from the standing state (46,) (``with_variance``: :func:`imagine`'s)."""
    return imagine(
        model_state, params, start_state, setup.model, setup.controller, setup.ctrl_dt, setup.gait_steps,
        with_variance=with_variance,
    )


def scoring_fn(model_state: ModelState, start_state: Array, setup: ImaginationSetup) -> ScoringFn:
    """The QD core's scoring function of the ensemble's predictions from ``start_state`` (46,).

    Genotypes (B, 36) -> the predicted descriptors (B, 2), fitnesses (B,) and validity (B,),
    extras ``disagreement`` (B,) and ``local_end_pose`` (B, 3) (the real archive's extras).
    """

    def score(genotypes: Array) -> tuple[Array, Array, Array, Extras]:
        if setup.batch_sharding is not None:
            genotypes = jax.lax.with_sharding_constraint(genotypes, setup.batch_sharding)
        pred = predict(model_state, genotypes, start_state, setup)
        extras = {"disagreement": pred.disagreement, "local_end_pose": pred.final_pose}
        return pred.descriptor, pred.fitness, pred.valid, extras

    return score


@partial(jax.jit, static_argnames="setup")
def imagined_repertoire(
    key: PRNGKey, real: Repertoire, model_state: ModelState, start_state: Array, setup: ImaginationSetup
) -> tuple[Repertoire, Array, Array]:
    """Run QD in imagination from ``real`` with ``setup.emitter``.

    Args:
        key: PRNG key (the emitter's).
        real: the real repertoire (extras ``disagreement`` (C,), ``local_end_pose`` (C, 3)).
        model_state: the trained ensemble.
        start_state: (46,) model state every imagined behaviour starts from.
        setup: static settings.

    Returns:
        The imagined repertoire (extras ``disagreement`` and ``local_end_pose`` filled with
        predictions), the number of additions () and the number of generations ().
    """
    state = map_elites.start(key, real, setup.emitter)
    score = scoring_fn(model_state, start_state, setup)
    state, added, generations = map_elites.run_until(state, score, setup.num_added, setup.max_generations)
    return state.repertoire, added, generations
