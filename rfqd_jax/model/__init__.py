"""Dynamics model: probabilistic ensemble, replay buffer, training and imagination.

:func:`train` trains models stacked on a leading seed axis (one model: S = 1, e.g. with
:func:`rfqd_jax.seed_axis.stack_trees` and :func:`rfqd_jax.seed_axis.take_seed`).

Layouts of states, actions and targets: :mod:`rfqd_jax.state`; of transitions (one
model step of ``ModelConfig.model_step`` control steps): :mod:`rfqd_jax.model.replay_buffer`.
"""

from rfqd_jax.model.ensemble import EnsembleDense, GaussianEnsemble, ensemble_from_config
from rfqd_jax.model.imagination import Prediction, imagine, pairwise_disagreement
from rfqd_jax.model.normalizer import Normalizer, fit_normalizer, identity_normalizer
from rfqd_jax.model.replay_buffer import (
    ReplayBuffer,
    add_trajectories,
    add_trajectory,
    holdout_mask,
    init_buffer,
    input_dim,
    train_mask,
    transitions,
)
from rfqd_jax.model.epoch import evaluate, gaussian_nll, train_epoch
from rfqd_jax.model.model_state import ModelState, fit_normalizers, init_model_state
from rfqd_jax.model.training import TrainReport, train

__all__ = [
    "EnsembleDense",
    "GaussianEnsemble",
    "ModelState",
    "Normalizer",
    "Prediction",
    "ReplayBuffer",
    "TrainReport",
    "add_trajectories",
    "add_trajectory",
    "ensemble_from_config",
    "evaluate",
    "fit_normalizer",
    "fit_normalizers",
    "gaussian_nll",
    "holdout_mask",
    "identity_normalizer",
    "imagine",
    "init_buffer",
    "init_model_state",
    "input_dim",
    "pairwise_disagreement",
    "train",
    "train_epoch",
    "train_mask",
    "transitions",
]
