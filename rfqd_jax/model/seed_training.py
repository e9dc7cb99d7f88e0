"""Model training for S seeds at once: ``training.train``'s semantics, vmapped epochs, per-seed early stopping."""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.replay_buffer import ReplayBuffer, holdout_mask, input_dim, train_mask
from rfqd_jax.model.training import ModelState, TrainReport, evaluate, fit_normalizers, split_counts, train_epoch
from rfqd_jax.seed_axis import where_seeds
from rfqd_jax.types import Array, PRNGKey


@dataclass
class _EarlyStopping:
    """``training.train``'s stopping rule for S seeds at once (host side, float64 like Python floats).

    Attributes:
        best_loss: (S,) lowest stopping-set MSE so far.
        best_epoch: (S,) epoch of ``best_loss`` (0 = before training).
        stale: (S,) epochs in a row without a significant gain.
        epochs: (S,) epochs the seed has run.
        active: (S,) the seed is still training.
    """

    best_loss: np.ndarray
    best_epoch: np.ndarray
    stale: np.ndarray
    epochs: np.ndarray
    active: np.ndarray

    @classmethod
    def start(cls, initial_loss: np.ndarray) -> _EarlyStopping:
        """State before the first epoch, from the (S,) initial stopping-set MSE."""
        zeros = np.zeros(initial_loss.shape, np.int64)
        return cls(initial_loss.copy(), zeros, zeros.copy(), zeros.copy(), np.ones(initial_loss.shape, bool))

    def update(self, epoch: int, loss: np.ndarray, config: ModelConfig) -> np.ndarray:
        """Account epoch ``epoch`` of stopping-set MSE ``loss`` (S,); returns the (S,) seeds whose best it is."""
        significant = self.best_loss - loss > config.min_improvement * np.abs(self.best_loss)
        improved = self.active & (loss < self.best_loss)
        self.best_loss = np.where(improved, loss, self.best_loss)
        self.best_epoch = np.where(improved, epoch, self.best_epoch)
        self.stale = np.where(self.active, np.where(significant, 0, self.stale + 1), self.stale)
        self.epochs = np.where(self.active, epoch, self.epochs)
        self.active = self.active & (self.stale < config.patience)
        return improved


@partial(jax.jit, static_argnames=("fraction", "std_floor"))
def _prepare(
    model_state: ModelState, buffer: ReplayBuffer, fraction: float, std_floor: float
) -> tuple[ModelState, Array, Array, Array]:
    """Per seed: refit normalisers, count the split, pick the stopping set.

    Returns:
        The model states, (S,) training and (S,) hold-out counts, and the (S, capacity)
        stopping-set masks (hold-out, or training where the hold-out set is empty).
    """

    def one(state: ModelState, buf: ReplayBuffer) -> tuple[ModelState, Array, Array, Array]:
        num_train, num_holdout = split_counts(buf, fraction)
        mask = jnp.where(num_holdout > 0, holdout_mask(buf, fraction), train_mask(buf, fraction))
        return fit_normalizers(state, buf, std_floor), num_train, num_holdout, mask

    return jax.vmap(one)(model_state, buffer)


@partial(jax.jit, static_argnames="config")
def _evaluate_seeds(
    model_state: ModelState, buffer: ReplayBuffer, mask: Array, config: ModelConfig
) -> dict[str, Array]:
    """:func:`~rfqd_jax.model.training.evaluate` per seed; each metric (S,)."""
    return jax.vmap(lambda m, b, k: evaluate(m, b, k, config))(model_state, buffer, mask)


@partial(jax.jit, static_argnames=("config", "bound_penalty_weight"))
def _epoch_seeds(
    model_state: ModelState, buffer: ReplayBuffer, keys: PRNGKey, config: ModelConfig, bound_penalty_weight: float
) -> tuple[PRNGKey, ModelState, dict[str, Array]]:
    """Split each seed's key (S,) like ``train`` does, then one :func:`train_epoch` per seed."""
    keys, subs = jax.vmap(jax.random.split, out_axes=1)(keys)
    epoch = jax.vmap(lambda m, b, k: train_epoch(m, b, k, config, bound_penalty_weight))
    model_state, metrics = epoch(model_state, buffer, subs)
    return keys, model_state, metrics


def _f64(values: Array) -> np.ndarray:
    """(S,) device values as float64 on the host, the Python floats ``train`` compares."""
    return np.asarray(jax.device_get(values), np.float64)


def train_seeds(
    model_state: ModelState,
    buffer: ReplayBuffer,
    keys: PRNGKey,
    config: ModelConfig,
    std_floor: float = 1e-6,
    bound_penalty_weight: float = 0.01,
) -> tuple[ModelState, list[TrainReport]]:
    """:func:`~rfqd_jax.model.training.train` for S seeds at once, its semantics per seed.

    Every seed's normalisers are refit, then vmapped epochs run until every seed has met
    the early-stopping rule (``config.patience`` epochs without a relative gain of
    ``config.min_improvement``) or ``config.max_epochs``. A seed that has stopped keeps
    the weights of its best epoch (possibly epoch 0) while the others go on.

    Args:
        model_state: S model states (leading seed axis).
        buffer: S replay buffers.
        keys: (S,) training keys.
        config: the model config shared by the seeds.
        std_floor: normaliser floor, as in ``train``.
        bound_penalty_weight: log-std bound penalty, as in ``train``.

    Returns:
        The S best model states and one report per seed (``seconds`` is the shared wall time).

    Raises:
        ValueError: a seed's buffer holds no training transition, or the buffers hold
            transitions of another model step.
    """
    if buffer.inputs.shape[-1] != input_dim(config.model_step):
        width = buffer.inputs.shape[-1]
        raise ValueError(f"the buffers hold inputs of width {width}, not of model step {config.model_step}")
    start = time.perf_counter()
    model_state, num_train, num_holdout, mask = _prepare(model_state, buffer, config.holdout_fraction, std_floor)
    num_train, num_holdout = np.asarray(num_train), np.asarray(num_holdout)
    if np.any(num_train == 0):
        raise ValueError(f"the replay buffer of seed index {int(np.argmin(num_train))} holds no training transition")
    metrics = jax.device_get(_evaluate_seeds(model_state, buffer, mask, config))
    mse, nll, train_nll = [_f64(metrics["mse"])], [_f64(metrics["nll"])], []
    stopping = _EarlyStopping.start(mse[0])
    best_state = model_state
    for epoch in range(1, config.max_epochs + 1):
        keys, model_state, epoch_metrics = _epoch_seeds(model_state, buffer, keys, config, bound_penalty_weight)
        metrics = jax.device_get(_evaluate_seeds(model_state, buffer, mask, config))
        mse.append(_f64(metrics["mse"]))
        nll.append(_f64(metrics["nll"]))
        train_nll.append(_f64(epoch_metrics["train_nll"]))
        improved = stopping.update(epoch, mse[-1], config)
        if improved.any():
            best_state = where_seeds(jnp.asarray(improved), model_state, best_state)
        if not stopping.active.any():
            break
    seconds = time.perf_counter() - start
    reports = [
        TrainReport(
            epochs=int(stopping.epochs[s]),
            best_epoch=int(stopping.best_epoch[s]),
            num_train=int(num_train[s]),
            num_holdout=int(num_holdout[s]),
            stopping_set="holdout" if num_holdout[s] > 0 else "train",
            initial_loss=float(mse[0][s]),
            best_loss=float(stopping.best_loss[s]),
            holdout_mse=tuple(float(m[s]) for m in mse[: stopping.epochs[s] + 1]),
            holdout_nll=tuple(float(m[s]) for m in nll[: stopping.epochs[s] + 1]),
            train_nll=tuple(float(m[s]) for m in train_nll[: stopping.epochs[s]]),
            seconds=seconds,
        )
        for s in range(len(num_train))
    ]
    return best_state, reports
