"""QD in imagination (DA-QD): Iso+LineDD generations scored by the ensemble, on device.

From a copy of the real repertoire, imagined generations run inside one jitted
``lax.while_loop`` until ``num_added`` solutions were added (new or improved cells) or
``max_generations`` were run; no host round trip per generation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp

from rfqd_jax.config import Config, ControllerConfig, ImaginationConfig, ModelConfig, VariationConfig
from rfqd_jax.model.imagination import Prediction, imagine
from rfqd_jax.model.training import ModelState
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

    @classmethod
    def from_config(cls, config: Config) -> "ImaginationSetup":
        """Pick the relevant sections of a run config."""
        return cls(
            model=config.model,
            controller=config.controller,
            variation=config.variation,
            imagination=config.imagination,
            ctrl_dt=config.world.ctrl_dt,
            gait_steps=BehaviourTiming.from_config(config.world).gait_steps,
        )


def predict(model_state: ModelState, params: Params, start_state: Array, setup: ImaginationSetup) -> Prediction:
    """Imagined outcome of ``params`` (B, 36) from the standing state (46,)."""
    return imagine(model_state, params, start_state, setup.model, setup.controller, setup.ctrl_dt, setup.gait_steps)


@partial(jax.jit, static_argnames="setup")
def imagined_repertoire(
    key: PRNGKey, real: Repertoire, model_state: ModelState, start_state: Array, setup: ImaginationSetup
) -> tuple[Repertoire, Array, Array]:
    """Run QD in imagination from ``real``.

    Returns:
        The imagined repertoire (extras ``disagreement`` and ``local_end_pose`` filled with
        predictions), the number of additions () and the number of generations ().
    """
    cfg = setup.imagination

    def cond(carry: tuple[Repertoire, Array, Array, PRNGKey]) -> Array:
        _, added, generations, _ = carry
        return (added < cfg.num_added) & (generations < cfg.max_generations)

    def body(carry: tuple[Repertoire, Array, Array, PRNGKey]) -> tuple[Repertoire, Array, Array, PRNGKey]:
        repertoire, added, generations, k = carry
        k, sub = jax.random.split(k)
        offspring = emit(sub, repertoire, cfg.batch_size, setup.variation)
        pred = predict(model_state, offspring, start_state, setup)
        extras = {"disagreement": pred.disagreement, "local_end_pose": pred.final_pose}
        repertoire, status = add(repertoire, offspring, pred.descriptor, pred.fitness, extras, pred.valid)
        return repertoire, added + jnp.sum(status != AddStatus.NOT_ADDED), generations + 1, k

    init = (real, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), key)
    repertoire, added, generations, _ = jax.lax.while_loop(cond, body, init)
    return repertoire, added, generations
