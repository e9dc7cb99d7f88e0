"""One dynamics model's state: weights, optimiser and normalisers, and how each is made.

The model state is one pytree (:class:`ModelState`), checkpointable as is. The trainer
(:mod:`rfqd_jax.model.training`) holds S of them on a leading seed axis.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.ensemble import ensemble_from_config
from rfqd_jax.model.normalizer import Normalizer, fit_normalizer, identity_normalizer
from rfqd_jax.model.replay_buffer import ReplayBuffer, input_dim
from rfqd_jax.state import DELTA_DIM
from rfqd_jax.types import Array, PRNGKey


@flax.struct.dataclass
class ModelState:
    """Everything that defines a trained model (config aside).

    Attributes:
        params: flax parameters of :class:`~rfqd_jax.model.ensemble.GaussianEnsemble`
            (kernels (E, in, out), biases (E, out), log-std bounds (49,)).
        opt_state: optax adamw state.
        input_normalizer: statistics of the (46 + 18 n) inputs.
        target_normalizer: statistics of the 49 targets.
        step: () int32 number of Adam steps taken.
    """

    params: dict[str, Any]
    opt_state: optax.OptState
    input_normalizer: Normalizer
    target_normalizer: Normalizer
    step: Array


def _decay_mask(params: dict[str, Any]) -> dict[str, Any]:
    """Weight decay on kernels only (not on biases or log-std bounds)."""
    return jax.tree_util.tree_map_with_path(lambda path, _: getattr(path[-1], "key", None) == "kernel", params)


def make_optimizer(config: ModelConfig) -> optax.GradientTransformation:
    """adamw with the configured learning rate and weight decay (kernels only)."""
    return optax.adamw(config.learning_rate, weight_decay=config.weight_decay, mask=_decay_mask)


@partial(jax.jit, static_argnames="config")
def init_model_state(key: PRNGKey, config: ModelConfig) -> ModelState:
    """Fresh weights, optimiser state and identity normalisers for ``config``.

    One program per config (bit-equal to the layer-by-layer eager initialisation, measured on
    the CPU), where eager initialisation compiles every layer's shape on its own.
    """
    model = ensemble_from_config(config)
    dummy = jnp.zeros((config.ensemble_size, 1, input_dim(config.model_step)), jnp.float32)
    params = model.init(key, dummy)["params"]
    return ModelState(
        params=params,
        opt_state=make_optimizer(config).init(params),
        input_normalizer=identity_normalizer(input_dim(config.model_step)),
        target_normalizer=identity_normalizer(DELTA_DIM),
        step=jnp.zeros((), jnp.int32),
    )


@partial(jax.jit, static_argnames=("std_floor",))
def fit_normalizers(model_state: ModelState, buffer: ReplayBuffer, std_floor: float = 1e-6) -> ModelState:
    """Refit both normalisers on the buffer's valid transitions."""
    return model_state.replace(
        input_normalizer=fit_normalizer(buffer.inputs, buffer.valid, std_floor),
        target_normalizer=fit_normalizer(buffer.targets, buffer.valid, std_floor),
    )
