"""Per-feature z-scoring of model inputs and targets.

A :class:`Normalizer` holds a mean and a standard deviation per feature, fit on the
valid rows of the replay buffer (:mod:`rfqd_jax.model.replay_buffer`) and stored in
the model state (:class:`rfqd_jax.model.model_state.ModelState`). The standard deviation
is floored at ``std_floor`` so a (nearly) constant feature cannot blow up.
"""

from __future__ import annotations

import flax.struct
import jax.numpy as jnp

from rfqd_jax.types import Array


@flax.struct.dataclass
class Normalizer:
    """Feature statistics.

    Attributes:
        mean: (D,) per-feature mean.
        std: (D,) per-feature standard deviation, > 0.
    """

    mean: Array
    std: Array

    def normalize(self, x: Array) -> Array:
        """z-scores (..., D) of raw values (..., D)."""
        return (x - self.mean) / self.std

    def denormalize(self, z: Array) -> Array:
        """Raw values (..., D) of z-scores (..., D)."""
        return z * self.std + self.mean


def identity_normalizer(dim: int) -> Normalizer:
    """Normaliser of ``dim`` features with mean 0 and std 1 (the state before any fit)."""
    return Normalizer(mean=jnp.zeros((dim,), jnp.float32), std=jnp.ones((dim,), jnp.float32))


def fit_normalizer(data: Array, mask: Array, std_floor: float = 1e-6) -> Normalizer:
    """Mean and std of the rows of ``data`` (N, D) where ``mask`` (N,) is true.

    Two-pass (mean, then centred second moment) in float32. With no valid row the
    result is the identity normaliser.

    Args:
        data: (N, D) rows; rows outside ``mask`` may hold anything finite or not.
        mask: (N,) bool, the rows to use.
        std_floor: lower bound of the returned std.

    Returns:
        The fitted :class:`Normalizer` with (D,) mean and std.
    """
    weight = mask.astype(jnp.float32)[:, None]
    count = jnp.sum(weight)
    safe = jnp.where(mask[:, None], data, 0.0)
    mean = jnp.sum(safe, axis=0) / jnp.maximum(count, 1.0)
    var = jnp.sum(weight * (safe - mean) ** 2, axis=0) / jnp.maximum(count, 1.0)
    std = jnp.where(count > 0, jnp.maximum(jnp.sqrt(var), std_floor), 1.0)
    return Normalizer(mean=mean.astype(jnp.float32), std=std.astype(jnp.float32))
