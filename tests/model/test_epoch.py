"""One model's numerics: NLL values, bootstrap sampling, hold-out, evaluation, no recompilation, checkpoints."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from rfqd_jax.model.ensemble import ensemble_from_config
from rfqd_jax.model.epoch import evaluate, gaussian_nll, train_epoch
from rfqd_jax.model.model_state import fit_normalizers, init_model_state
from rfqd_jax.model.replay_buffer import holdout_mask, train_mask
from tests.helpers import compilations
from tests.model.problems import SMALL, full_precision, linear_problem, synthetic_buffer  # noqa: F401 (autouse fixture)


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
