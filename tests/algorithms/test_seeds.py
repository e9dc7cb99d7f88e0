"""A seed axis: each seed of a runner of S seeds runs as it runs alone (S = 1)."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

from rfqd_jax import arenas
from rfqd_jax.algorithms.runner import Runner
from rfqd_jax.qd.repertoire import is_filled
from rfqd_jax.seed_axis import take_seed
from rfqd_jax.world.seed_worlds import MjxSeedWorlds, MujocoSeedWorlds, _stack_models
from rfqd_jax.config import ArenaConfig, Config, ControllerConfig, WorldConfig, load_config
from rfqd_jax.world.scene import build_scene
from tests.helpers import PINNED_ROOM, SMALL_CIRCLE, TINY, assert_row_matches, compile_count, still_params, tripod_params, upend, upend_mjx

SEEDS = [0, 1]
EVALUATIONS = 30
# Predictions of the model: the model's arithmetic may round differently with the number of
# seeds in the last bit, and Adam's normalised steps carry those bits up; everything else is exact.
MODEL_FIELDS = {"disagreement": {"rel_tol": 5e-3}}
BACKEND_TOLERANCE_M = 0.01
# A room with one seeded column per seed, as in tests/sharding_checks.check_batched_mjx.
ROOM = ["arena.kind=room", "arena.num_columns=1"]

def _config(algorithm: str, *extra: str) -> Config:
    return load_config(overrides=TINY + SMALL_CIRCLE + [f"loop.algorithm={algorithm}", *extra])


def _alone(config: Config, seed: int) -> Runner:
    """A runner of ``seed`` alone (S = 1)."""
    return Runner(config, [seed])


def _without_seed(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "seed"}


def _sequential(config: Config, seed: int) -> tuple[list[dict], Runner]:
    runner = _alone(config, seed)
    return [_without_seed(runner.step()[0]) for _ in range(EVALUATIONS)], runner


def _assert_same_rows(batched: list[list[dict]], sequential: list[list[dict]]) -> None:
    """Row by row: every field equal, model predictions within MODEL_FIELDS' relative tolerance."""
    for evaluation, rows in enumerate(batched):
        for s, row in enumerate(rows):
            row = dict(row)
            assert row.pop("seed") == SEEDS[s]
            expected = sequential[s][evaluation]
            assert row.keys() == expected.keys()
            assert_row_matches(row, expected, MODEL_FIELDS, (evaluation, s))


def _assert_same_archives(batched: Runner, runners: list[Runner]) -> None:
    for s, runner in enumerate(runners):
        for field in ("genotypes", "fitnesses", "descriptors"):
            expected = np.asarray(getattr(runner.state.real, field)[0])
            np.testing.assert_array_equal(np.asarray(getattr(batched.state.real, field)[s]), expected)


def test_rf_qd_batched_equals_sequential_runs():
    # recovery starts 0.1 m before the unsafe set; the fallback at once, so that one seed falls back
    config = _config("rf_qd", "arena.beta=0.1", "selection.refill_on_fallback=false")
    sequential, runners = zip(*(_sequential(config, s) for s in SEEDS))
    batched = Runner(config, SEEDS)
    rows = [batched.step() for _ in range(EVALUATIONS)]
    _assert_same_rows(rows, list(sequential))
    _assert_same_archives(batched, list(runners))
    # the run exercised the per-seed masks: seeds in different modes at one evaluation, a
    # refill needed by one seed only, fallbacks and recoveries, one seed recovering while the
    # other still draws random gaits (random_init = 8)
    assert any(r[0]["mode"] != r[1]["mode"] for r in rows)
    assert any({r[0]["mode"], r[1]["mode"]} == {"random", "recovery"} for r in rows[:8])
    refills = np.diff(np.array([[row["refills"] for row in r] for r in rows]), axis=0)
    assert any(step[0] != step[1] for step in refills)
    last = rows[-1]
    assert all(r["recovery_steps"] > 0 for r in last)
    assert sorted(r["fallbacks"] > 0 for r in last) == [False, True]  # one seed fell back, one did not
    assert all(r["retrains"] == 4 for r in last)
    reports = [runner.last_train_reports[0] for runner in runners]
    assert [(r.epochs, r.best_epoch, r.num_train) for r in batched.last_train_reports] == [
        (r.epochs, r.best_epoch, r.num_train) for r in reports
    ]


def test_escapes_of_a_pinned_seed_batched_equal_sequential_runs():
    """Seed 0 is pinned among its columns (``tests/algorithms/test_runner.py``): its escape gaits, in
    the random initialisation and after it, are the sequential run's, beside seed 1's other modes."""
    config = _config("rf_qd", *PINNED_ROOM)
    sequential, runners = zip(*(_sequential(config, s) for s in SEEDS))
    batched = Runner(config, SEEDS)
    rows = [batched.step() for _ in range(EVALUATIONS)]
    _assert_same_rows(rows, list(sequential))
    _assert_same_archives(batched, list(runners))
    modes = [r[0]["mode"] for r in rows]
    init = config.loop.random_init
    assert "escape" in modes[:init] and "escape" in modes[init:], modes
    assert any(r[0]["mode"] == "escape" and r[1]["mode"] != "escape" for r in rows)


def test_refill_on_fallback_refills_where_the_run_would_fall_back_and_batched_equals_sequential():
    """The runs (the default) agree with the literal ones up to their first fallback, where they refill instead."""
    plain_config = _config("rf_qd", "arena.beta=0.1", "selection.refill_on_fallback=false")
    config = _config("rf_qd", "arena.beta=0.1")
    plain, option = _alone(plain_config, 0), _alone(config, 0)
    for _ in range(EVALUATIONS):
        a, b = plain.step()[0], option.step()[0]
        if a["fallbacks"] > 0:
            break
        assert a == b
    assert a["fallbacks"] == 1, "the plain run never fell back"
    assert b["refills"] == a["refills"] + 1  # a refill where the plain run fell back
    assert (a["fallback_refills"], b["fallback_refills"]) == (0, 1)
    # the batch axis follows the same per-seed rule
    sequential, runners = zip(*(_sequential(config, s) for s in SEEDS))
    batched = Runner(config, SEEDS)
    rows = [batched.step() for _ in range(EVALUATIONS)]
    _assert_same_rows(rows, list(sequential))
    _assert_same_archives(batched, list(runners))


def test_vanilla_qd_batched_equals_sequential_runs_bit_for_bit():
    config = _config("vanilla_qd")
    sequential, runners = zip(*(_sequential(config, s) for s in SEEDS))
    batched = Runner(config, SEEDS)
    rows = [batched.step() for _ in range(EVALUATIONS)]
    for evaluation, per_seed in enumerate(rows):
        assert [_without_seed(r) for r in per_seed] == [seq[evaluation] for seq in sequential]
    _assert_same_archives(batched, list(runners))
    assert all(r["resets"] > 0 for r in rows[-1])  # each seed was reset, on its own


def test_a_fallen_seed_alone_is_reset_and_batched_equals_sequential_runs():
    """Seed 1's robot is turned onto its back after one gait: it alone is reset after two falls in
    a row; every row equals its sequential run's, bit for bit (Vanilla-QD)."""
    config = _config("vanilla_qd", "loop.fall_reset_after=2")
    batched = Runner(config, SEEDS)
    runners = [_alone(config, s) for s in SEEDS]
    rows = [batched.step()]
    sequential = [[_without_seed(runner.step()[0])] for runner in runners]
    upend(batched.world, seed=1)
    upend(runners[1].world)
    rows += [batched.step() for _ in range(3)]
    for runner, seq in zip(runners, sequential):
        seq += [_without_seed(runner.step()[0]) for _ in range(3)]
    for evaluation, per_seed in enumerate(rows):
        assert [_without_seed(r) for r in per_seed] == [seq[evaluation] for seq in sequential]
    fallen = [r[1] for r in rows]
    assert [r["fell"] for r in fallen] == [False, True, True, False] and fallen[2]["reset"]
    assert fallen[-1]["fall_resets"] == 1 and rows[-1][0]["falls"] == rows[-1][0]["fall_resets"] == 0


def test_no_recompilation_after_warm_up():
    runner = Runner(_config("rf_qd"), SEEDS)
    for _ in range(16):  # random steps, a first training, refills, selections, a retrain
        runner.step()
    counters = lambda: jax.device_get(runner.state.counters)  # noqa: E731 (a host copy: no jitted indexing)
    refills, retrains = counters().refills.sum(), counters().retrains[0]
    before = compile_count()
    for _ in range(EVALUATIONS - 16):
        runner.step()
    assert compile_count() == before
    assert counters().retrains[0] > retrains  # the window holds retraining ...
    assert counters().refills.sum() > refills  # ... and a refill


def test_seeds_must_be_distinct():
    with pytest.raises(ValueError, match="distinct"):
        Runner(_config("rf_qd"), [3, 3])


@pytest.mark.slow
def test_mjx_seed_worlds_have_their_own_scene_data_and_resets():
    """Per-seed column layouts in one vmapped MJX call agree with C (the tripod turns over on seed
    0's column in both); a reset touches one seed only; a robot on its back falls in both backends."""
    world, arena = WorldConfig(), ArenaConfig(kind="room")
    scenes = [build_scene(world, arena, np.array(c)) for c in ([[0.45, 0.0]], [[-1.0, 1.0]])]
    mjx_worlds = MjxSeedWorlds(scenes, world, ControllerConfig())
    c_worlds = MujocoSeedWorlds(scenes, world, ControllerConfig())
    params = jnp.asarray(np.stack([tripod_params()] * 2))
    result, expected = mjx_worlds.execute(params), c_worlds.execute(params)
    for outcome in (result, expected):
        assert np.asarray(outcome.collided).tolist() == [True, False]  # only seed 0 has a column ahead
        assert np.asarray(outcome.fell).tolist() == [True, False]  # the tripod climbs it and turns over
    np.testing.assert_allclose(np.asarray(result.descriptor), np.asarray(expected.descriptor), atol=BACKEND_TOLERANCE_M)
    walked = np.asarray(mjx_worlds.poses())
    for worlds in (mjx_worlds, c_worlds):
        worlds.reset(np.array([True, False]))
    poses = np.asarray(mjx_worlds.poses())
    np.testing.assert_allclose(poses[0], np.asarray(c_worlds.poses())[0], atol=1e-6)
    np.testing.assert_array_equal(poses[1], walked[1])
    # seed 1 turned onto its back falls in both backends (seed 0 stands still), and a reset stands it up
    upend_mjx(mjx_worlds, 1)
    upend(c_worlds, seed=1)
    still_then_tripod = jnp.asarray(np.stack([still_params(), tripod_params()]))
    for worlds in (mjx_worlds, c_worlds):
        assert np.asarray(worlds.execute(still_then_tripod).fell).tolist() == [False, True]
        worlds.reset(np.array([False, True]))
        assert np.asarray(worlds.execute(still_then_tripod).fell).tolist() == [False, False]
    # the runner drives the same kind of world (room, one seeded column per seed) step by step
    mjx_room = ["world.backend=mjx", "arena.kind=room", "arena.num_columns=1"]
    mjx_room += ["loop.algorithm=vanilla_qd", "loop.random_init=2"]
    runner = Runner(load_config(overrides=TINY + mjx_room), SEEDS)
    assert not np.array_equal(np.asarray(runner.arena.column_centres[0]), np.asarray(runner.arena.column_centres[1]))
    rows = [runner.step() for _ in range(3)]
    assert [r["mode"] for r in rows[-1]] == ["variation", "variation"]
    assert all(np.isfinite(r["x"]) and r["evaluation"] == 3 for r in rows[-1])


def _leaves(tree: object) -> list:
    """Leaves of ``tree``, None (an unmapped vmap axis) kept as a leaf."""
    return jax.tree_util.tree_leaves(tree, is_leaf=lambda x: x is None)


def test_one_seed_mjx_batch_holds_the_scene_of_that_seed_in_a_larger_batch():
    """Seed 3 alone (every model leaf shared) and beside seed 0 (geom leaves stacked) run one scene.

    Model leaves, reset data and obstacles of seed 3 equal its own ``mjx.put_model`` and reset
    data in both batches, so the 5.6 mm between the two programs' first behaviours of seed 3
    is rounding, not another scene (the next test).
    """
    config = _config("vanilla_qd", "world.backend=mjx", *ROOM)
    columns = [arenas.columns(arenas.build_arena(config.arena, seed)) for seed in (0, 3)]
    scenes = [build_scene(config.world, config.arena, c) for c in columns]
    models = [mjx.put_model(scene.model) for scene in scenes]
    alone, alone_axes = _stack_models(models[1:])
    pair, pair_axes = _stack_models(models)
    assert all(axis is None for axis in _leaves(alone_axes))
    assert 0 in _leaves(pair_axes)  # the two column layouts differ
    for own, one, two, axis in zip(_leaves(models[1]), _leaves(alone), _leaves(pair), _leaves(pair_axes)):
        np.testing.assert_array_equal(np.asarray(one), np.asarray(own))
        np.testing.assert_array_equal(np.asarray(two[1] if axis == 0 else two), np.asarray(own))
    np.testing.assert_array_equal(scenes[0].obstacle_geoms, scenes[1].obstacle_geoms)
    one_data = MjxSeedWorlds(scenes[1:], config.world, config.controller).get_state()["mjx_data"]
    two_data = MjxSeedWorlds(scenes, config.world, config.controller).get_state()["mjx_data"]
    for one, two in zip(_leaves(one_data), _leaves(two_data)):
        np.testing.assert_array_equal(one[0], two[1])


def test_a_foot_touchdown_splits_nearby_gaits_of_seed_3_by_millimetres():
    """Seed 3's first gait (room, one column, MuJoCo C): its end jumps by mm for genotypes 1e-5 apart.

    Measured: foot_4 reaches the floor in one 5 ms substep or the next (2.2 s into the
    behaviour; the column is 1.2 m away), and the end lands on one of a few branches 4 or
    7 mm apart. Before that touchdown the MJX program of seed 3 alone is 1.2e-3 rad/s from the
    C world in the joint velocities (the sequential MJX world 3.5e-4), as far as a 1e-5
    genotype change takes the C world (2e-4 to 2.4e-3): it lands on the 7 mm branch (x 5.6 mm
    off), where the C world also ends, to 1e-5 m, for the first of these 1e-5 changes.
    """
    runner = _alone(_config("vanilla_qd", *ROOM), 3)
    row = runner.step()[0]
    real = take_seed(runner.state.real, 0)
    genotype = np.asarray(real.genotypes)[np.asarray(is_filled(real))][0]
    world = runner.world  # the one robot
    amplitudes = np.zeros(36, np.float32)
    amplitudes[0::3] = 1.0  # amplitudes only: the phases and duties stay on their samples
    directions = amplitudes * np.random.default_rng(0).standard_normal((8, 36)).astype(np.float32)
    moved = {}
    for scale in (1e-6, 1e-5):
        ends = []
        for direction in directions:
            world.reset(np.array([True]))
            result = world.execute(jnp.asarray(genotype + np.float32(scale) * direction)[None])
            ends.append(np.asarray(result.end_pose[0, :2]))
        moved[scale] = np.linalg.norm(np.array(ends) - [row["x"], row["y"]], axis=1)
    assert moved[1e-6].max() < 1e-5  # continuous nearby ...
    assert moved[1e-5].min() < 1e-4 and moved[1e-5].max() > 3e-3  # ... and a jump 1e-5 away
