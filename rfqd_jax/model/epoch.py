"""One model's training epoch and its evaluation, unbatched: the body the trainer maps over seeds.

All functions take the static :class:`~rfqd_jax.config.ModelConfig` and work on fixed-shape,
masked buffers, so they never recompile as the buffer fills.

Loss per Adam step: for each member, the mean Gaussian NLL (per target dimension, in
normalised target space) on its OWN bootstrap batch of ``batch_size`` training
transitions drawn with replacement, summed over members, plus
``bound_penalty_weight * (sum(max_log_std) - sum(min_log_std))``.

Hold-out: the valid transitions selected by :func:`~rfqd_jax.model.replay_buffer.holdout_mask`
(``holdout_fraction`` of them, fixed by insertion index); :func:`evaluate` measures the
members' mean predictions on it, and the trainer stops on its MSE.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import optax

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.ensemble import bound_penalty, ensemble_from_config
from rfqd_jax.model.model_state import ModelState, make_optimizer
from rfqd_jax.model.replay_buffer import ReplayBuffer, holdout_mask, train_mask
from rfqd_jax.types import Array, PRNGKey

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def gaussian_nll(mean: Array, log_std: Array, target: Array) -> Array:
    """Elementwise negative log-likelihood (...) of ``target`` under N(mean, exp(log_std)^2)."""
    return 0.5 * ((target - mean) * jnp.exp(-log_std)) ** 2 + log_std + _HALF_LOG_2PI


@partial(jax.jit, static_argnames=("fraction",))
def split_counts(buffer: ReplayBuffer, fraction: float) -> tuple[Array, Array]:
    """Numbers () of training and hold-out transitions in the buffer."""
    hold = holdout_mask(buffer, fraction)
    return jnp.sum(buffer.valid & ~hold), jnp.sum(hold)


@partial(jax.jit, static_argnames=("config", "bound_penalty_weight"))
def train_epoch(
    model_state: ModelState,
    buffer: ReplayBuffer,
    key: PRNGKey,
    config: ModelConfig,
    bound_penalty_weight: float = 0.01,
) -> tuple[ModelState, dict[str, Array]]:
    """``config.steps_per_epoch`` adamw steps, each member on its own bootstrap batch.

    Batches of ``config.batch_size`` per member are drawn with replacement from the
    training (non-hold-out) valid transitions; the buffer must hold at least one.

    Returns:
        The updated state and metrics: ``train_loss`` (mean total loss over the steps),
        ``train_nll`` (mean per-member NLL over the steps), ``train_nll_last`` (last step's).
    """
    model = ensemble_from_config(config)
    optimizer = make_optimizer(config)
    mask = train_mask(buffer, config.holdout_fraction)
    indices = jnp.nonzero(mask, size=buffer.capacity, fill_value=0)[0]
    num_train = jnp.maximum(jnp.sum(mask), 1)
    e, b = config.ensemble_size, config.batch_size

    def loss_fn(params: dict[str, Any], x: Array, y: Array) -> tuple[Array, Array]:
        mean, log_std = model.apply({"params": params}, x)
        member_nll = jnp.mean(gaussian_nll(mean, log_std, y), axis=(1, 2))  # (E,)
        loss = jnp.sum(member_nll) + bound_penalty_weight * bound_penalty(params)
        return loss, jnp.mean(member_nll)

    def step(state: ModelState, step_key: PRNGKey) -> tuple[ModelState, tuple[Array, Array]]:
        rows = indices[jax.random.randint(step_key, (e, b), 0, num_train)]  # (E, B)
        x = state.input_normalizer.normalize(buffer.inputs[rows])
        y = state.target_normalizer.normalize(buffer.targets[rows])
        (loss, nll), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params, x, y)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        return state.replace(params=params, opt_state=opt_state, step=state.step + 1), (loss, nll)

    model_state, (losses, nlls) = jax.lax.scan(step, model_state, jax.random.split(key, config.steps_per_epoch))
    return model_state, {"train_loss": jnp.mean(losses), "train_nll": jnp.mean(nlls), "train_nll_last": nlls[-1]}


@partial(jax.jit, static_argnames=("config", "chunk_size"))
def evaluate(
    model_state: ModelState, buffer: ReplayBuffer, mask: Array, config: ModelConfig, chunk_size: int = 4096
) -> dict[str, Array]:
    """Mean-prediction MSE and NLL on the transitions where ``mask`` (capacity,) is true.

    Both are averaged over members, transitions and the 49 target dimensions, in
    normalised target space. The work is a loop over chunks of ``chunk_size`` masked
    transitions whose trip count follows the number of masked transitions, so a
    mostly empty buffer costs little and nothing recompiles.

    Returns:
        ``mse``, ``nll`` (0 when the mask is empty) and ``count`` (number of transitions).
    """
    model = ensemble_from_config(config)
    chunk = min(chunk_size, buffer.capacity)
    padded = -(-buffer.capacity // chunk) * chunk
    indices = jnp.nonzero(mask, size=padded, fill_value=0)[0]
    count = jnp.sum(mask)

    def body(i: Array, acc: Array) -> Array:
        rows = jax.lax.dynamic_slice(indices, (i * chunk,), (chunk,))
        live = (i * chunk + jnp.arange(chunk)) < count
        x = model_state.input_normalizer.normalize(buffer.inputs[rows])
        y = model_state.target_normalizer.normalize(buffer.targets[rows])
        x = jnp.broadcast_to(x, (config.ensemble_size,) + x.shape)
        mean, log_std = model.apply({"params": model_state.params}, x)
        se = jnp.mean((mean - y) ** 2, axis=(0, 2))  # (chunk,)
        nll = jnp.mean(gaussian_nll(mean, log_std, y), axis=(0, 2))
        return acc + jnp.stack([jnp.sum(jnp.where(live, se, 0.0)), jnp.sum(jnp.where(live, nll, 0.0))])

    num_chunks = (count + chunk - 1) // chunk
    sums = jax.lax.fori_loop(0, num_chunks, body, jnp.zeros((2,), jnp.float32))
    denom = jnp.maximum(count, 1).astype(jnp.float32)
    return {"mse": sums[0] / denom, "nll": sums[1] / denom, "count": count}
