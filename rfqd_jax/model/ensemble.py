"""Probabilistic ensemble: ONE flax module whose dense layers are batched over members.

Every layer holds a stacked kernel (E, in, out) and bias (E, out) and maps member
inputs (E, B, in) to (E, B, out) with one einsum, so E members cost one batched matmul
rather than E small ones (the idea of mbrl-lib's ``GaussianMLP``). Each member outputs a
Gaussian over the normalised model target: a mean and a log-std, the latter softly
bounded between a learned maximum and minimum (PETS, Chua et al. 2018):

    log_std = max - softplus(max - raw);  log_std = min + softplus(log_std - min)

Shapes (layouts in :mod:`rfqd_jax.state` and :mod:`rfqd_jax.model.replay_buffer`):
inputs (E, B, 46 + 18 n) normalised; outputs (E, B, 49) mean and (E, B, 49) log-std of
the normalised target ``[pose increment (3), state increment (46)]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from rfqd_jax.config import ModelConfig
from rfqd_jax.state import DELTA_DIM
from rfqd_jax.types import Array

Precision = Any  # None, a jax.lax.Precision or its name ("default", "high", "highest")

# LeCun-normal (truncated) per member: fan-in is axis -2 of the (E, in, out) kernel.
ensemble_kernel_init = nn.initializers.variance_scaling(
    1.0, "fan_in", "truncated_normal", in_axis=-2, out_axis=-1, batch_axis=(0,)
)


class EnsembleDense(nn.Module):
    """E independent dense layers applied to E input batches at once.

    Attributes:
        features: output width.
        ensemble_size: number of members E.
        precision: matmul precision of the einsum.
    """

    features: int
    ensemble_size: int
    precision: Precision = None

    @nn.compact
    def __call__(self, x: Array) -> Array:
        """Map member inputs (E, B, in) to (E, B, features)."""
        kernel = self.param("kernel", ensemble_kernel_init, (self.ensemble_size, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.ensemble_size, self.features))
        return jnp.einsum("ebi,eio->ebo", x, kernel, precision=self.precision) + bias[:, None, :]


class GaussianEnsemble(nn.Module):
    """Ensemble of ReLU MLPs, each predicting a diagonal Gaussian.

    Attributes:
        ensemble_size: number of members E.
        hidden_sizes: widths of the hidden layers.
        output_dim: width of the predicted target (49 for the hexapod model).
        init_max_log_std: initial value of the learned upper log-std bound.
        init_min_log_std: initial value of the learned lower log-std bound.
        precision: matmul precision of every layer.
    """

    ensemble_size: int
    hidden_sizes: Sequence[int]
    output_dim: int = DELTA_DIM
    init_max_log_std: float = 0.25
    init_min_log_std: float = -5.0
    precision: Precision = None

    def setup(self) -> None:
        e, p = self.ensemble_size, self.precision
        self.hidden = [EnsembleDense(h, e, p) for h in self.hidden_sizes]
        self.mean_head = EnsembleDense(self.output_dim, e, p)
        self.log_std_head = EnsembleDense(self.output_dim, e, p)
        self.max_log_std = self.param("max_log_std", nn.initializers.constant(self.init_max_log_std), (self.output_dim,))
        self.min_log_std = self.param("min_log_std", nn.initializers.constant(self.init_min_log_std), (self.output_dim,))

    def _features(self, x: Array) -> Array:
        for layer in self.hidden:
            x = jax.nn.relu(layer(x))
        return x

    def __call__(self, x: Array) -> tuple[Array, Array]:
        """Mean (E, B, out) and bounded log-std (E, B, out) of normalised inputs (E, B, in)."""
        h = self._features(x)
        raw = self.log_std_head(h)
        log_std = self.max_log_std - jax.nn.softplus(self.max_log_std - raw)
        log_std = self.min_log_std + jax.nn.softplus(log_std - self.min_log_std)
        return self.mean_head(h), log_std

    def predict_mean(self, x: Array) -> Array:
        """Mean (E, B, out) only (skips the log-std head): the deterministic rollout."""
        return self.mean_head(self._features(x))


def ensemble_from_config(config: ModelConfig, precision: Precision = None) -> GaussianEnsemble:
    """The ensemble described by ``config`` (members, hidden sizes) with the given precision."""
    return GaussianEnsemble(
        ensemble_size=config.ensemble_size, hidden_sizes=tuple(config.hidden_sizes), precision=precision
    )


def bound_penalty(params: dict[str, Any]) -> Array:
    """Sum of the max log-std bounds minus the sum of the min ones (keeps the bounds tight)."""
    return jnp.sum(params["max_log_std"]) - jnp.sum(params["min_log_std"])
