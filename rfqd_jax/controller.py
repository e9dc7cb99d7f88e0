"""The 36-parameter periodic open-loop controller of the pexod hexapod (docs/design.md).

For leg ``i``, ``params[6i:6i+3]`` are (amplitude, phase, duty) of the hip-yaw signal and
``params[6i+3:6i+6]`` those of one signal shared by the two pitch joints. A signal is a
square wave over one period (``+amp`` for ``floor(N * duty)`` of ``N`` samples, ``-amp``
for the rest), smoothed by a circular Gaussian kernel and rotated left by
``floor(N * phase)`` samples; a signal with a non-finite parameter is NaN throughout, so
the world can detect and discard it. Joint targets, in actuator order
``[hip_0, femur_0, tibia_0, hip_1, ...]``: hip = ``-hip_amplitude * s``,
femur = tibia = ``pitch_amplitude * s``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from rfqd_jax.config import ControllerConfig
from rfqd_jax.types import Array, Params

NUM_PARAMS = 36
NUM_LEGS = 6


def gaussian_kernel(half_width: int, sigma: float) -> np.ndarray:
    """Normalised Gaussian weights (2 * half_width + 1,) for circular smoothing."""
    offsets = np.arange(-half_width, half_width + 1, dtype=np.float64)
    weights = np.exp(-0.5 * (offsets / sigma) ** 2)
    return (weights / weights.sum()).astype(np.float32)


def signals(params: Params, config: ControllerConfig = ControllerConfig()) -> Array:
    """Smoothed, phase-shifted signals (..., 12, N): rows are [hip_0, pitch_0, hip_1, ...]."""
    n = config.samples_per_period
    triples = params.reshape(params.shape[:-1] + (2 * NUM_LEGS, 3))
    amp, phase, duty = triples[..., 0], triples[..., 1], triples[..., 2]
    idx = jnp.arange(n)
    high = jnp.floor(n * duty)[..., None]
    square = jnp.where(idx < high, 1.0, -1.0) * amp[..., None]
    half = config.kernel_half_width
    kernel = gaussian_kernel(half, config.kernel_sigma)
    smooth = sum(w * jnp.roll(square, -d, axis=-1) for d, w in zip(range(-half, half + 1), kernel))
    shift = jnp.floor(n * phase).astype(jnp.int32) % n
    gather = (idx + shift[..., None]) % n
    rotated = jnp.take_along_axis(smooth, gather, axis=-1)
    finite = jnp.all(jnp.isfinite(triples), axis=-1, keepdims=True)
    return jnp.where(finite, rotated, jnp.nan)


def _targets_from_signals(sig: Array, sample: Array, config: ControllerConfig) -> Array:
    """Joint targets (..., T, 18) from signals (..., 12, N) at integer samples (T,)."""
    values = jnp.take(sig, sample, axis=-1)  # (..., 12, T)
    values = jnp.swapaxes(values, -1, -2)  # (..., T, 12)
    hip = -config.hip_amplitude * values[..., 0::2]
    pitch = config.pitch_amplitude * values[..., 1::2]
    return jnp.stack([hip, pitch, pitch], axis=-1).reshape(values.shape[:-1] + (3 * NUM_LEGS,))


def sample_index(t: Array, config: ControllerConfig) -> Array:
    """Integer sample of the periodic table at time ``t`` (s); robust to float round-off."""
    n = config.samples_per_period
    return jnp.floor(jnp.asarray(t) * n / config.period_s + 1e-4).astype(jnp.int32) % n


def joint_targets(params: Params, t: Array, config: ControllerConfig = ControllerConfig()) -> Array:
    """Joint position targets (..., 18) of ``params`` (..., 36) at time ``t`` (scalar, s)."""
    sig = signals(params, config)
    return _targets_from_signals(sig, sample_index(t, config)[None], config)[..., 0, :]


def target_trajectory(
    params: Params, num_steps: int, ctrl_dt: float, config: ControllerConfig = ControllerConfig()
) -> Array:
    """Targets (..., num_steps, 18) at t = 0, ctrl_dt, ...: the actions of one gait."""
    times = jnp.arange(num_steps) * ctrl_dt
    return _targets_from_signals(signals(params, config), sample_index(times, config), config)

