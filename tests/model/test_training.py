"""Training: NLL values, bootstrap sampling, hold-out, early stopping, learning a known linear map."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.ensemble import ensemble_from_config
from rfqd_jax.model.replay_buffer import holdout_mask, init_buffer, train_mask
from rfqd_jax.model.training import (
    evaluate,
    fit_normalizers,
    gaussian_nll,
    init_model_state,
    train,
    train_epoch,
)
from tests.helpers import compilations


@pytest.fixture(autouse=True)
def full_precision():
    """Float32 matmuls even where the default is lower (TF32 on GPUs): the tests compare values."""
    with jax.default_matmul_precision("highest"):
        yield


# one small config and one buffer capacity for most tests, so they share compilations
SMALL = ModelConfig(ensemble_size=2, model_step=1, hidden_sizes=(32,), batch_size=32, steps_per_epoch=20, max_epochs=50, patience=2)
CAPACITY = 512


def synthetic_buffer(inputs: np.ndarray, targets: np.ndarray, capacity: int = CAPACITY):
    """Buffer holding the given (N, 64) inputs and (N, 49) targets as insertions 0..N-1."""
    n = inputs.shape[0]
    buffer = init_buffer(capacity, 1)
    return buffer.replace(
        inputs=buffer.inputs.at[:n].set(jnp.asarray(inputs, jnp.float32)),
        targets=buffer.targets.at[:n].set(jnp.asarray(targets, jnp.float32)),
        valid=buffer.valid.at[:n].set(True),
        insertion_index=buffer.insertion_index.at[:n].set(jnp.arange(n, dtype=jnp.int32)),
        count=jnp.int32(n),
    )


def linear_problem(num: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(64, 49)) / 8.0 * np.linspace(0.1, 3.0, 49)
    c = rng.normal(size=49)
    scale, offset = rng.uniform(0.5, 2.0, 64), rng.normal(size=64)

    def sample(n):
        x = rng.normal(size=(n, 64)) * scale + offset
        return x, x @ a + c

    x, y = sample(num)
    return x, y + 0.01 * rng.normal(size=y.shape), sample


def test_gaussian_nll_known_values():
    sigma = 2.0
    expected = 0.5 * (1.0 / sigma) ** 2 + math.log(sigma) + 0.5 * math.log(2 * math.pi)
    got = gaussian_nll(jnp.float32(0.0), jnp.log(jnp.float32(sigma)), jnp.float32(1.0))
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    # equals -log of the normal density at several points
    x = np.array([-3.0, 0.2, 5.0], np.float32)
    pdf = np.exp(-0.5 * ((x - 1.0) / 0.5) ** 2) / (0.5 * np.sqrt(2 * np.pi))
    np.testing.assert_allclose(gaussian_nll(1.0, jnp.log(0.5), jnp.asarray(x)), -np.log(pdf), rtol=1e-5)
    # the expected NLL of N(0, 1.5^2) samples is smallest at the true std
    samples = jnp.asarray(np.random.default_rng(0).normal(0.0, 1.5, 20000), jnp.float32)
    nll = [float(jnp.mean(gaussian_nll(0.0, jnp.log(s), samples))) for s in (0.75, 1.5, 3.0)]
    assert nll[1] < nll[0] and nll[1] < nll[2]


def test_learns_linear_dynamics_and_recovers_it():
    x, y, sample = linear_problem(3000)
    buffer = synthetic_buffer(x, y, 4096)
    config = ModelConfig(ensemble_size=2, model_step=1, hidden_sizes=(64, 64), batch_size=128, steps_per_epoch=50, max_epochs=40)
    state, report = train(init_model_state(jax.random.key(0), config), buffer, jax.random.key(1), config)
    assert report.stopping_set == "holdout" and report.num_holdout == int(holdout_mask(buffer, 0.1).sum())
    assert report.num_train + report.num_holdout == 3000
    assert report.best_loss < 0.02 * report.initial_loss, report
    assert len(report.holdout_mse) == report.epochs + 1 and len(report.train_nll) == report.epochs
    # fresh inputs from the same distribution: mean prediction within 10% (relative RMSE) of the true map
    x_new, y_new = sample(500)
    model = ensemble_from_config(config)
    z = state.input_normalizer.normalize(jnp.asarray(x_new, jnp.float32))
    mean, _ = model.apply({"params": state.params}, jnp.broadcast_to(z, (2,) + z.shape))
    pred = state.target_normalizer.denormalize(mean)
    rel_rmse = float(np.sqrt(np.mean((np.asarray(pred) - y_new) ** 2)) / np.std(y_new))
    assert rel_rmse < 0.1, rel_rmse
    assert int(state.step) == report.best_epoch * config.steps_per_epoch


def test_train_epoch_never_touches_holdout_or_empty_slots():
    x, y, _ = linear_problem(500, seed=1)
    buffer = synthetic_buffer(x, y)
    hold = holdout_mask(buffer, SMALL.holdout_fraction)
    poison = hold | ~buffer.valid
    buffer = buffer.replace(targets=jnp.where(poison[:, None], jnp.nan, buffer.targets))
    state = init_model_state(jax.random.key(0), SMALL)  # identity normalisers: NaNs would reach the loss
    state, metrics = train_epoch(state, buffer, jax.random.key(1), SMALL)
    assert all(bool(jnp.all(jnp.isfinite(p))) for p in jax.tree.leaves(state.params))
    assert np.isfinite(float(metrics["train_nll"]))
    assert np.isnan(float(evaluate(state, buffer, hold, SMALL)["mse"]))  # the poisoned rows were there
    assert np.isfinite(float(evaluate(state, buffer, train_mask(buffer, SMALL.holdout_fraction), SMALL)["mse"]))


def test_members_draw_their_own_bootstrap_batches():
    x, y, _ = linear_problem(500, seed=2)
    buffer = synthetic_buffer(x, y)
    state = fit_normalizers(init_model_state(jax.random.key(0), SMALL), buffer)
    same = jax.tree.map(lambda p: jnp.broadcast_to(p[:1], p.shape) if p.ndim >= 2 else p, state.params)
    state = state.replace(params=same)
    state, _ = train_epoch(state, buffer, jax.random.key(1), SMALL)
    kernel = state.params["hidden_0"]["kernel"]
    assert float(jnp.max(jnp.abs(kernel[0] - kernel[1]))) > 1e-4  # identical members drifted apart


def test_evaluate_matches_direct_computation():
    x, y, _ = linear_problem(300, seed=3)
    buffer = synthetic_buffer(x, y)
    state = fit_normalizers(init_model_state(jax.random.key(0), SMALL), buffer)
    mask = holdout_mask(buffer, 0.1)
    got = evaluate(state, buffer, mask, SMALL, chunk_size=7)  # several chunks, the last one partial
    rows = np.flatnonzero(np.asarray(mask))
    z = state.input_normalizer.normalize(buffer.inputs[rows])
    t = state.target_normalizer.normalize(buffer.targets[rows])
    mean, log_std = ensemble_from_config(SMALL).apply({"params": state.params}, jnp.broadcast_to(z, (2,) + z.shape))
    assert int(got["count"]) == len(rows)
    np.testing.assert_allclose(got["mse"], jnp.mean((mean - t) ** 2), rtol=1e-5)
    np.testing.assert_allclose(got["nll"], jnp.mean(gaussian_nll(mean, log_std, t)), rtol=1e-5)


def test_early_stopping_on_unlearnable_targets_keeps_best_state():
    rng = np.random.default_rng(4)
    buffer = synthetic_buffer(rng.normal(size=(400, 64)), rng.normal(size=(400, 49)))  # pure noise
    config = SMALL
    state, report = train(init_model_state(jax.random.key(0), config), buffer, jax.random.key(1), config)
    assert report.epochs < config.max_epochs
    # the last `patience` epochs brought no 1% gain over the best loss before each of them
    mse = report.holdout_mse
    for epoch in range(report.epochs - config.patience + 1, report.epochs + 1):
        assert min(mse[:epoch]) - mse[epoch] <= config.min_improvement * min(mse[:epoch])
    assert report.best_loss == min(report.holdout_mse)
    kept = evaluate(state, buffer, holdout_mask(buffer, 0.1), config)["mse"]
    np.testing.assert_allclose(kept, report.best_loss, rtol=1e-6)


def test_no_holdout_falls_back_to_training_set_and_empty_buffer_raises():
    x, y, _ = linear_problem(100, seed=5)
    config = ModelConfig(
        ensemble_size=2, model_step=1, hidden_sizes=(16,), batch_size=16, steps_per_epoch=2, max_epochs=2, holdout_fraction=0.0
    )
    _, report = train(init_model_state(jax.random.key(0), config), synthetic_buffer(x, y, 128), jax.random.key(1), config)
    assert report.stopping_set == "train" and report.num_holdout == 0 and report.num_train == 100
    with pytest.raises(ValueError, match="no training transition"):
        train(init_model_state(jax.random.key(0), config), init_buffer(128, 1), jax.random.key(1), config)


def test_no_recompilation_as_the_buffer_fills():
    x, y, _ = linear_problem(500, seed=6)
    state = init_model_state(jax.random.key(0), SMALL)
    small, full = synthetic_buffer(x[:50], y[:50]), synthetic_buffer(x, y)
    state, _ = train_epoch(fit_normalizers(state, small), small, jax.random.key(1), SMALL)
    evaluate(state, small, holdout_mask(small, 0.1), SMALL)
    sizes = tuple(compilations(f) for f in (train_epoch, evaluate, fit_normalizers))
    state, _ = train_epoch(fit_normalizers(state, full), full, jax.random.key(2), SMALL)
    evaluate(state, full, holdout_mask(full, 0.1), SMALL)
    assert tuple(compilations(f) for f in (train_epoch, evaluate, fit_normalizers)) == sizes


def test_model_state_checkpoint_round_trip(tmp_path):
    x, y, _ = linear_problem(200, seed=7)
    buffer = synthetic_buffer(x, y)
    state = fit_normalizers(init_model_state(jax.random.key(0), SMALL), buffer)
    state, _ = train_epoch(state, buffer, jax.random.key(1), SMALL)
    checkpointer = ocp.StandardCheckpointer()
    checkpointer.save(tmp_path / "model", state)
    checkpointer.wait_until_finished()
    restored = checkpointer.restore(tmp_path / "model", init_model_state(jax.random.key(5), SMALL))
    assert jax.tree.structure(restored) == jax.tree.structure(state)
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(state)):
        np.testing.assert_array_equal(a, b)
