"""The model trainer: S models (S >= 1) trained on their own buffers, each with its own early stopping.

:func:`train` takes model states and replay buffers stacked on a leading seed axis (one run
is S = 1) and runs, per seed: refit the normalisers on the seed's buffer, then epochs of
:func:`~rfqd_jax.model.epoch.train_epoch` until ``config.patience`` epochs in a row have not
lowered the stopping-set MSE by a relative ``config.min_improvement`` below the best so far,
or ``config.max_epochs``. The stopping set is the hold-out set, or the training transitions
when the hold-out set is empty. Each seed keeps the weights of its best epoch (possibly
epoch 0: the input weights with the refit normalisers).

Each epoch is one program over the seed axis (``config.seed_mapping``,
:func:`~rfqd_jax.seed_axis.map_seeds`): with ``"map"``, the default, the body is one model's
unbatched epoch and seed s's weights are bit for bit those it gets in a batch of any size,
whatever the other seeds' data, and a seed that has stopped skips its epochs; with
``"vmap"`` the seeds' epochs are batched, every seed runs every epoch and the rounding
depends on S. The stopping rule runs on the host in float64, on the float32 MSEs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.epoch import evaluate, split_counts, train_epoch
from rfqd_jax.model.model_state import ModelState, fit_normalizers
from rfqd_jax.model.replay_buffer import ReplayBuffer, holdout_mask, input_dim, train_mask
from rfqd_jax.seed_axis import map_seeds, where_seeds
from rfqd_jax.types import Array, PRNGKey


@dataclass(frozen=True)
class TrainReport:
    """What one call of :func:`train` did for one seed.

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
        seconds: wall time of the call (shared by the seeds of one call).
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


@dataclass
class _EarlyStopping:
    """The stopping rule for S seeds (host side, float64).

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


@partial(jax.jit, static_argnames=("config", "std_floor", "mesh"))
def _prepare(
    model_state: ModelState, buffer: ReplayBuffer, config: ModelConfig, std_floor: float, mesh: Mesh | None
) -> tuple[ModelState, dict[str, Array]]:
    """Per seed: refit the normalisers, count the split, pick and evaluate the stopping set.

    Returns:
        The S model states and per seed: ``num_train``, ``num_holdout`` (S,), the stopping-set
        ``mask`` (S, capacity), its ``mse`` and ``nll`` (S,).
    """
    fraction = config.holdout_fraction

    def one(state: ModelState, buf: ReplayBuffer) -> tuple[ModelState, dict[str, Array]]:
        state = fit_normalizers(state, buf, std_floor)
        num_train, num_holdout = split_counts(buf, fraction)
        mask = jnp.where(num_holdout > 0, holdout_mask(buf, fraction), train_mask(buf, fraction))
        metrics = evaluate(state, buf, mask, config)
        return state, {"num_train": num_train, "num_holdout": num_holdout, "mask": mask, "mse": metrics["mse"], "nll": metrics["nll"]}

    return map_seeds(one, (model_state, buffer), config.seed_mapping, mesh)


@partial(jax.jit, static_argnames=("config", "bound_penalty_weight", "mesh"))
def _epoch(
    model_state: ModelState,
    buffer: ReplayBuffer,
    keys: PRNGKey,
    mask: Array,
    active: Array,
    config: ModelConfig,
    bound_penalty_weight: float,
    mesh: Mesh | None,
) -> tuple[ModelState, PRNGKey, dict[str, Array]]:
    """One epoch and its evaluation per ``active`` (S,) seed; the others pass (NaN metrics).

    Each seed's key (S,) is split into the next key and the epoch's. Returns the states, the
    next keys and ``train_nll``, ``mse``, ``nll`` (S,) on the stopping sets ``mask`` (S, capacity).
    """

    def one(state: ModelState, buf: ReplayBuffer, key: PRNGKey, stop_mask: Array, live: Array):
        key, sub = jax.random.split(key)

        def run(state: ModelState) -> tuple[ModelState, dict[str, Array]]:
            state, epoch_metrics = train_epoch(state, buf, sub, config, bound_penalty_weight)
            metrics = evaluate(state, buf, stop_mask, config)
            return state, {"train_nll": epoch_metrics["train_nll"], "mse": metrics["mse"], "nll": metrics["nll"]}

        def skip(state: ModelState) -> tuple[ModelState, dict[str, Array]]:
            return state, {name: jnp.float32(jnp.nan) for name in ("train_nll", "mse", "nll")}

        state, metrics = jax.lax.cond(live, run, skip, state)
        return state, key, metrics

    return map_seeds(one, (model_state, buffer, keys, mask, active), config.seed_mapping, mesh)


def _f64(values: Array) -> np.ndarray:
    """(S,) values as float64 on the host: the rule compares float32 MSEs in float64."""
    return np.asarray(values, np.float64)


def train(
    model_state: ModelState,
    buffer: ReplayBuffer,
    keys: PRNGKey,
    config: ModelConfig,
    *,
    mesh: Mesh | None = None,
    std_floor: float = 1e-6,
    bound_penalty_weight: float = 0.01,
) -> tuple[ModelState, list[TrainReport]]:
    """Train S models, warm-started from ``model_state``, each on its own buffer (module docstring).

    Args:
        model_state: S model states (leading seed axis S >= 1).
        buffer: S replay buffers (leading seed axis).
        keys: (S,) training keys.
        config: the model config shared by the seeds; ``config.seed_mapping`` picks how the
            seeds' epochs run (:func:`~rfqd_jax.seed_axis.map_seeds`).
        mesh: the 1-D device mesh the seed axis is split over, if any (S divisible by its size).
        std_floor: the normalisers' smallest standard deviation.
        bound_penalty_weight: weight of the log-std bound penalty in the loss.

    Returns:
        The S best model states (leading seed axis) and one report per seed.

    Raises:
        ValueError: a seed's buffer holds no training transition, the buffers hold
            transitions of another model step, or the seed axes differ.
    """
    if buffer.inputs.ndim != 3 or buffer.inputs.shape[-1] != input_dim(config.model_step):
        shape = buffer.inputs.shape
        raise ValueError(f"the buffers hold inputs of shape {shape}, not (S, capacity, {input_dim(config.model_step)}) of model step {config.model_step}")
    sizes = {buffer.inputs.shape[0], keys.shape[0], *(leaf.shape[0] for leaf in jax.tree_util.tree_leaves(model_state))}
    if len(sizes) != 1 or keys.ndim != 1:
        raise ValueError(f"model states, buffers and (S,) keys must share one leading seed axis, got sizes {sorted(sizes)}")
    start = time.perf_counter()
    model_state, prepared = _prepare(model_state, buffer, config, std_floor, mesh)
    host = jax.device_get({k: v for k, v in prepared.items() if k != "mask"})
    num_train, num_holdout = np.asarray(host["num_train"]), np.asarray(host["num_holdout"])
    if np.any(num_train == 0):
        raise ValueError(f"the replay buffer of seed index {int(np.argmin(num_train))} holds no training transition")
    mse, nll, train_nll = [_f64(host["mse"])], [_f64(host["nll"])], []
    stopping = _EarlyStopping.start(mse[0])
    best_state = model_state
    for epoch in range(1, config.max_epochs + 1):
        active = jnp.asarray(stopping.active)
        model_state, keys, metrics = _epoch(
            model_state, buffer, keys, prepared["mask"], active, config, bound_penalty_weight, mesh
        )
        metrics = jax.device_get(metrics)
        mse.append(_f64(metrics["mse"]))
        nll.append(_f64(metrics["nll"]))
        train_nll.append(_f64(metrics["train_nll"]))
        improved = stopping.update(epoch, mse[-1], config)
        if improved.any():
            best_state = where_seeds(jnp.asarray(improved), model_state, best_state)
        if not stopping.active.any():
            break
    seconds = time.perf_counter() - start
    return best_state, [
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
