"""The trainer over a seed axis: learning a known map, each seed's own early stopping, and a seed's
weights bit for bit the same in batches of 1, 2 and 4 whatever the other seeds train on."""

import functools
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.config import ModelConfig
from rfqd_jax.model.ensemble import ensemble_from_config
from rfqd_jax.model.epoch import evaluate, train_epoch
from rfqd_jax.model.model_state import fit_normalizers, init_model_state
from rfqd_jax.model.replay_buffer import holdout_mask, init_buffer, train_mask
from rfqd_jax.model.training import train
from rfqd_jax.seed_axis import stack_trees, take_seed
from tests.model.problems import SMALL, full_precision, linear_problem, synthetic_buffer  # noqa: F401 (autouse fixture)

STOP = replace(SMALL, steps_per_epoch=5, max_epochs=12)
"""Short epochs: the learnable seeds run all 12, the contrary seed stops after two."""


def _train(models, buffers, keys, config=STOP):
    """``train`` on lists of per-seed states, buffers and keys."""
    return train(stack_trees(models), stack_trees(buffers), jnp.stack(keys), config)


@functools.cache
def _seeds():
    """Four seeds' inputs (init state, buffer, key), unlike each other: a learnable map (the seed
    followed through the batches), a map whose hold-out targets are its training targets negated
    (training raises the hold-out MSE: the seed stops early and keeps epoch 0), four transitions
    without a hold-out set (insertion indices 1-4 hash outside the 10 %), another learnable map."""
    learnable, other = linear_problem(300, seed=1)[:2], linear_problem(200, seed=3)[:2]
    tiny = tuple(a[:4] for a in linear_problem(4, seed=2)[:2])
    x, y = linear_problem(100, seed=4)[:2]
    hold = np.asarray(holdout_mask(synthetic_buffer(x, y), SMALL.holdout_fraction))[:100, None]
    buffers = [
        synthetic_buffer(*learnable),
        synthetic_buffer(x, np.where(hold, -y, y)),
        synthetic_buffer(*tiny, first_index=1),
        synthetic_buffer(*other),
    ]
    return [(init_model_state(jax.random.key(s), STOP), b, jax.random.key(10 + s)) for s, b in enumerate(buffers)]


@functools.cache
def _runs(order: tuple[int, ...], config: ModelConfig = STOP):
    """The trained states and reports of the seeds of ``_seeds()`` at ``order``, in one batch."""
    seeds = [_seeds()[i] for i in order]
    return _train(*zip(*seeds), config=config)


def _assert_same_seed(a, b, where):
    """Two model states (no seed axis) equal bit for bit, leaf by leaf."""
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=str(where))


def _timeless(report):
    return replace(report, seconds=0.0)


def test_learns_linear_dynamics_and_recovers_it():
    x, y, sample = linear_problem(3000)
    buffer = synthetic_buffer(x, y, 4096)
    config = ModelConfig(ensemble_size=2, model_step=1, hidden_sizes=(64, 64), batch_size=128, steps_per_epoch=50, max_epochs=40)
    states, (report,) = _train([init_model_state(jax.random.key(0), config)], [buffer], [jax.random.key(1)], config)
    state = take_seed(states, 0)
    assert report.stopping_set == "holdout" and report.num_holdout == int(holdout_mask(buffer, 0.1).sum())
    assert report.num_train + report.num_holdout == 3000
    assert report.best_loss < 0.02 * report.initial_loss, report
    assert len(report.holdout_mse) == report.epochs + 1 and len(report.train_nll) == report.epochs
    # fresh inputs from the same distribution: mean prediction within 10% (relative RMSE) of the true map
    x_new, y_new = sample(500)
    z = state.input_normalizer.normalize(jnp.asarray(x_new, jnp.float32))
    mean, _ = ensemble_from_config(config).apply({"params": state.params}, jnp.broadcast_to(z, (2,) + z.shape))
    pred = state.target_normalizer.denormalize(mean)
    rel_rmse = float(np.sqrt(np.mean((np.asarray(pred) - y_new) ** 2)) / np.std(y_new))
    assert rel_rmse < 0.1, rel_rmse
    assert int(state.step) == report.best_epoch * config.steps_per_epoch


def test_a_seed_trains_bit_for_bit_alike_in_batches_of_one_two_and_four():
    """Seed 0 alone, after the contrary seed, and third among all four; and every seed of the four
    as alone: weights, optimiser state, normalisers and reports (wall time aside) equal."""
    alone = [_runs((s,)) for s in range(4)]
    for order in ((1, 0), (3, 2, 0, 1)):
        states, reports = _runs(order)
        for position, s in enumerate(order):
            _assert_same_seed(take_seed(states, position), take_seed(alone[s][0], 0), (order, s))
            assert _timeless(reports[position]) == _timeless(alone[s][1][0]), (order, s)


def test_the_kept_weights_are_those_of_the_unbatched_epochs():
    """Seed 0 inside the batch of four: the kept state is the refit state after ``best_epoch``
    unbatched epochs, each key split off as ``train`` does, and every logged hold-out MSE is
    the unbatched evaluation's."""
    state, buffer, key = _seeds()[0]
    states, reports = _runs((3, 2, 0, 1))
    report = reports[2]
    mask = holdout_mask(buffer, STOP.holdout_fraction)
    state = fit_normalizers(state, buffer)
    mse = [float(evaluate(state, buffer, mask, STOP)["mse"])]
    best = state if report.best_epoch == 0 else None
    for epoch in range(1, report.epochs + 1):
        key, sub = jax.random.split(key)
        state, _ = train_epoch(state, buffer, sub, STOP)
        mse.append(float(evaluate(state, buffer, mask, STOP)["mse"]))
        best = state if epoch == report.best_epoch else best
    assert tuple(mse) == report.holdout_mse
    _assert_same_seed(take_seed(states, 2), best, "unbatched")


def test_each_seed_stops_on_its_own_and_keeps_its_best_weights():
    states, reports = _runs((3, 2, 0, 1))
    contrary, learnable = reports[3], reports[2]
    assert contrary.epochs == STOP.patience < learnable.epochs == STOP.max_epochs
    for position, (s, report) in enumerate(zip((3, 2, 0, 1), reports)):
        _, buffer, _ = _seeds()[s]
        mse = report.holdout_mse
        assert len(mse) == report.epochs + 1 and len(report.holdout_nll) == report.epochs + 1
        assert len(report.train_nll) == report.epochs and np.all(np.isfinite(report.train_nll))
        assert report.initial_loss == mse[0] and report.best_loss == min(mse) == mse[report.best_epoch]
        if report.epochs < STOP.max_epochs:  # stopped: its last `patience` epochs gained no 1 % on the best before them
            for epoch in range(report.epochs - STOP.patience + 1, report.epochs + 1):
                assert min(mse[:epoch]) - mse[epoch] <= STOP.min_improvement * min(mse[:epoch])
        kept = take_seed(states, position)
        assert int(kept.step) == report.best_epoch * STOP.steps_per_epoch
        stopping = holdout_mask(buffer, 0.1) if report.num_holdout else train_mask(buffer, 0.1)
        assert float(evaluate(kept, buffer, stopping, STOP)["mse"]) == report.best_loss
        assert report.num_train + report.num_holdout == int(buffer.valid.sum())
        assert report.num_holdout == int(holdout_mask(buffer, 0.1).sum())
    assert contrary.best_epoch == 0  # it kept the weights it came with, its normalisers refit
    state, buffer, _ = _seeds()[1]
    _assert_same_seed(take_seed(states, 3), fit_normalizers(state, buffer), "epoch 0")
    tiny = reports[1]
    assert (tiny.stopping_set, tiny.num_train, tiny.num_holdout) == ("train", 4, 0)
    assert [r.stopping_set for r in reports] == ["holdout", "train", "holdout", "holdout"]


def test_vmapped_seeds_stop_alike_within_rounding():
    """``seed_mapping=vmap`` batches the seeds' epochs: the same stopping decisions here, the
    weights and losses within the rounding of batched matmuls (measured: 1.1e-5 on the CPU)."""
    vmapped = replace(STOP, seed_mapping="vmap")
    order = (3, 2, 0, 1)
    (states, reports), (exact, exact_reports) = _runs(order, vmapped), _runs(order)
    for position in range(len(order)):
        got, want = reports[position], exact_reports[position]
        assert (got.epochs, got.best_epoch, got.stopping_set) == (want.epochs, want.best_epoch, want.stopping_set)
        np.testing.assert_allclose(got.holdout_mse, want.holdout_mse, rtol=1e-4)
        for a, b in zip(jax.tree_util.tree_leaves(take_seed(states, position).params), jax.tree_util.tree_leaves(take_seed(exact, position).params)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-4)


def test_refuses_a_buffer_without_training_data_and_mismatched_inputs():
    state, buffer, key = _seeds()[0]
    with pytest.raises(ValueError, match="seed index 1 holds no training transition"):
        _train([state, state], [buffer, init_buffer(buffer.capacity, 1)], [key, key])
    with pytest.raises(ValueError, match="one leading seed axis"):
        train(stack_trees([state, state]), stack_trees([buffer, buffer]), jnp.stack([key]), STOP)
    with pytest.raises(ValueError, match="not \\(S, capacity, 82\\) of model step 2"):
        _train([state], [buffer], [key], replace(STOP, model_step=2))
