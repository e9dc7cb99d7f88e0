"""Training of the ensemble on the replay buffer: bootstrap batches, hold-out, early stopping.

The model state is one pytree (:class:`ModelState`), checkpointable as is. All jitted
functions take the static :class:`~rfqd_jax.config.ModelConfig` and work on fixed-shape,
masked buffers, so they never recompile as the buffer fills.

Loss per Adam step: for each member, the mean Gaussian NLL (per target dimension, in
normalised target space) on its OWN bootstrap batch of ``batch_size`` training
transitions drawn with replacement, summed over members, plus
``bound_penalty_weight * (sum(max_log_std) - sum(min_log_std))``.

Hold-out: the valid transitions selected by :func:`~rfqd_jax.model.replay_buffer.holdout_mask`
(``holdout_fraction`` of them, fixed by insertion index). Early stopping watches the
hold-out MSE of the members' mean predictions in normalised target space.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.ensemble import bound_penalty, ensemble_from_config
from rfqd_jax.model.normalizer import Normalizer, fit_normalizer, identity_normalizer
from rfqd_jax.model.replay_buffer import ReplayBuffer, holdout_mask, input_dim, train_mask
from rfqd_jax.state import DELTA_DIM
from rfqd_jax.types import Array, PRNGKey

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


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


@dataclass(frozen=True)
class TrainReport:
    """What one call of :func:`train` did.

    Attributes:
        epochs: epochs run.
        best_epoch: epoch of the lowest stopping-set MSE, whose weights were kept (0 = before training).
        num_train: training transitions.
        num_holdout: hold-out transitions.
        stopping_set: "holdout", or "train" when the hold-out set was empty.
        initial_loss: stopping-set MSE before the first epoch.
        best_loss: stopping-set MSE of the kept weights (the lowest seen).
        holdout_mse: stopping-set MSE after each epoch (epoch 0 first).
        holdout_nll: stopping-set mean NLL after each epoch (epoch 0 first).
        train_nll: mean training NLL during each epoch.
        seconds: wall time of the call.
    """

    epochs: int
    best_epoch: int
    num_train: int
    num_holdout: int
    stopping_set: str
    initial_loss: float
    best_loss: float
    holdout_mse: tuple[float, ...]
    holdout_nll: tuple[float, ...]
    train_nll: tuple[float, ...]
    seconds: float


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


def gaussian_nll(mean: Array, log_std: Array, target: Array) -> Array:
    """Elementwise negative log-likelihood (...) of ``target`` under N(mean, exp(log_std)^2)."""
    return 0.5 * ((target - mean) * jnp.exp(-log_std)) ** 2 + log_std + _HALF_LOG_2PI


@partial(jax.jit, static_argnames=("std_floor",))
def fit_normalizers(model_state: ModelState, buffer: ReplayBuffer, std_floor: float = 1e-6) -> ModelState:
    """Refit both normalisers on the buffer's valid transitions."""
    return model_state.replace(
        input_normalizer=fit_normalizer(buffer.inputs, buffer.valid, std_floor),
        target_normalizer=fit_normalizer(buffer.targets, buffer.valid, std_floor),
    )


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


def train(
    model_state: ModelState,
    buffer: ReplayBuffer,
    key: PRNGKey,
    config: ModelConfig,
    std_floor: float = 1e-6,
    bound_penalty_weight: float = 0.01,
) -> tuple[ModelState, TrainReport]:
    """Refit the normalisers, then train with early stopping, warm-started from ``model_state``.

    Runs :func:`train_epoch` up to ``config.max_epochs`` times and stops once
    ``config.patience`` epochs in a row have not lowered the hold-out MSE by a relative
    ``config.min_improvement`` below the best so far. Returns the state of the epoch
    with the lowest hold-out MSE (possibly epoch 0: the input weights with the refit
    normalisers). When the
    hold-out set is empty, the training transitions serve as stopping set.

    Raises:
        ValueError: the buffer holds no training transition, or transitions of another model step.
    """
    if buffer.model_step != config.model_step:
        raise ValueError(f"the buffer holds transitions of {buffer.model_step} control steps, the model expects {config.model_step}")
    start = time.perf_counter()
    model_state = fit_normalizers(model_state, buffer, std_floor)
    num_train, num_holdout = (int(c) for c in split_counts(buffer, config.holdout_fraction))
    if num_train == 0:
        raise ValueError("the replay buffer holds no training transition")
    if num_holdout > 0:
        stopping_set, mask = "holdout", holdout_mask(buffer, config.holdout_fraction)
    else:
        stopping_set, mask = "train", train_mask(buffer, config.holdout_fraction)

    metrics = evaluate(model_state, buffer, mask, config)
    mse, nll, train_nll = [float(metrics["mse"])], [float(metrics["nll"])], []
    best_state, best_loss, best_epoch, stale, epoch = model_state, mse[0], 0, 0, 0
    for epoch in range(1, config.max_epochs + 1):
        key, sub = jax.random.split(key)
        model_state, epoch_metrics = train_epoch(model_state, buffer, sub, config, bound_penalty_weight)
        metrics = evaluate(model_state, buffer, mask, config)
        mse.append(float(metrics["mse"]))
        nll.append(float(metrics["nll"]))
        train_nll.append(float(epoch_metrics["train_nll"]))
        significant = best_loss - mse[-1] > config.min_improvement * abs(best_loss)
        if mse[-1] < best_loss:
            best_state, best_loss, best_epoch = model_state, mse[-1], epoch
        stale = 0 if significant else stale + 1
        if stale >= config.patience:
            break
    report = TrainReport(
        epochs=epoch,
        best_epoch=best_epoch,
        num_train=num_train,
        num_holdout=num_holdout,
        stopping_set=stopping_set,
        initial_loss=mse[0],
        best_loss=best_loss,
        holdout_mse=tuple(mse),
        holdout_nll=tuple(nll),
        train_nll=tuple(train_nll),
        seconds=time.perf_counter() - start,
    )
    return best_state, report
