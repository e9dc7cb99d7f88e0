"""Synthetic training problems the model tests share: linear maps and buffers built from them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.replay_buffer import init_buffer

# one small config and one buffer capacity for most tests, so they share compilations
SMALL = ModelConfig(ensemble_size=2, model_step=1, hidden_sizes=(32,), batch_size=32, steps_per_epoch=20, max_epochs=50, patience=2)
CAPACITY = 512


@pytest.fixture(autouse=True)
def full_precision():
    """Float32 matmuls even where the default is lower (TF32 on GPUs): the tests compare values.

    Autouse in every test module that imports it."""
    with jax.default_matmul_precision("highest"):
        yield


def synthetic_buffer(inputs: np.ndarray, targets: np.ndarray, capacity: int = CAPACITY, first_index: int = 0):
    """Buffer holding the given (N, 64) inputs and (N, 49) targets as insertions ``first_index`` onwards."""
    n = inputs.shape[0]
    buffer = init_buffer(capacity, 1)
    return buffer.replace(
        inputs=buffer.inputs.at[:n].set(jnp.asarray(inputs, jnp.float32)),
        targets=buffer.targets.at[:n].set(jnp.asarray(targets, jnp.float32)),
        valid=buffer.valid.at[:n].set(True),
        insertion_index=buffer.insertion_index.at[:n].set(first_index + jnp.arange(n, dtype=jnp.int32)),
        count=jnp.int32(first_index + n),
    )


def linear_problem(num: int, seed: int = 0):
    """(num, 64) inputs, their (num, 49) noisy targets of a random linear map, and a sampler of fresh pairs."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(64, 49)) / 8.0 * np.linspace(0.1, 3.0, 49)
    c = rng.normal(size=49)
    scale, offset = rng.uniform(0.5, 2.0, 64), rng.normal(size=64)

    def sample(n):
        x = rng.normal(size=(n, 64)) * scale + offset
        return x, x @ a + c

    x, y = sample(num)
    return x, y + 0.01 * rng.normal(size=y.shape), sample

