"""The reset-free loop on the real hexapod (MuJoCo C world), with small models."""

import typing
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.algorithms.resets import ResetRule, needs_reset, stays_down
from rfqd_jax.algorithms.runner import Runner
from rfqd_jax.algorithms.variants import ALGORITHMS
from rfqd_jax.config import LoopConfig, load_config
from rfqd_jax.algorithms.run_state import seed_step_keys
from tests.helpers import PINNED_ROOM, TINY, compile_count, count_compiles, upend

SMALL = [
    "model.hidden_sizes=[32, 32]",
    "model.model_step=10",
    "model.max_epochs=15",
    "model.replay_capacity=20000",
    "imagination.batch_size=64",
    "imagination.num_added=30",
    "imagination.max_generations=8",
    "imagination.candidate_capacity=32",
]
"""A larger model than :data:`~tests.helpers.TINY`, for the tests whose claim needs a model that
imagines well: RF-QD safer than the baselines, an RF-QD candidate walking into a column (with
TINY's none does in 40 evaluations). The others run :data:`TINY` (whose programs the
checkpoint, CLI and replication tests compile into the persistent cache too), setting the
loop's schedule (random initialisation, retraining) themselves."""

class One:
    """A runner of one seed whose ``step`` returns that seed's row (``seed`` left out)."""

    def __init__(self, runner: Runner) -> None:
        self.runner = runner

    def step(self) -> dict:
        return {k: v for k, v in self.runner.step()[0].items() if k != "seed"}

    def __getattr__(self, name: str) -> object:
        return getattr(self.runner, name)


def _runner(algorithm: str, *extra: str, base: list[str] = TINY) -> One:
    return One(Runner(load_config(overrides=base + [f"loop.algorithm={algorithm}", *extra])))


def _counter(runner: One, name: str) -> int:
    """The run's counter ``name`` read on the host (no jitted indexing: nothing compiles)."""
    return int(np.asarray(getattr(runner.state.counters, name))[0])


def test_reset_rules_follow_the_paper():
    rule = {name: (a.reset_rule("circle"), a.reset_rule("room")) for name, a in ALGORITHMS.items()}
    assert rule["rf_qd"] == (ResetRule.OUTSIDE_MARGIN, ResetRule.NEVER)
    assert rule["vanilla_qd"] == (ResetRule.OUTSIDE_MARGIN, ResetRule.NEVER)
    assert rule["naive_da_qd"] == (ResetRule.NEVER, ResetRule.NEVER)
    assert rule["da_qd"] == (ResetRule.OUTSIDE_MARGIN, ResetRule.ON_COLLISION)
    assert set(ALGORITHMS) == set(typing.get_args(typing.get_type_hints(LoopConfig)["algorithm"]))
    assert needs_reset(ResetRule.OUTSIDE_MARGIN, jnp.float32(-0.6), 0.5, False)
    assert not needs_reset(ResetRule.OUTSIDE_MARGIN, jnp.float32(-0.4), 0.5, False)
    assert needs_reset(ResetRule.ON_COLLISION, jnp.float32(1.0), 0.5, True)
    assert not needs_reset(ResetRule.OUTSIDE_MARGIN, jnp.float32(np.nan), 0.5, False)
    assert stays_down(jnp.int32(3), 3) and not stays_down(jnp.int32(2), 3) and not stays_down(jnp.int32(100), 0)


def test_float32_thresholds_decide_as_the_float64_comparison():
    """A jitted float32 comparison with the thresholds decides as float64(distance) against the setting."""
    from rfqd_jax.algorithms.resets import above, below

    for value in (0.1, -0.5, 0.3, -0.15, 0.25):
        t_above, t_below = above(value), below(value)
        near = np.float32(value)
        for x in (near, np.nextafter(near, np.float32(-1)), np.nextafter(near, np.float32(1))):
            assert bool(x > t_above) == (float(x) > value), (value, x)
            assert bool(x < t_below) == (float(x) < value), (value, x)


def test_runs_are_reproducible_and_counters_consistent():
    rows = []
    for _ in range(2):
        runner = _runner("rf_qd", "loop.budget=30", "loop.random_init=20", "loop.retrain_every=10")
        rows.append([runner.step() for _ in range(30)])
    for a, b in zip(*rows):
        assert a == b
    last = rows[0][-1]
    assert last["evaluation"] == 30 and last["retrains"] == 2 and last["refills"] >= 1
    assert last["added_new"] == last["num_filled"]
    assert {r["mode"] for r in rows[0][:20]} == {"random"}
    assert {r["mode"] for r in rows[0][20:]} <= {"candidate", "recovery", "variation"}


def test_the_log_counts_the_candidates_left_in_the_buffer():
    """Each candidate step takes one gait from the buffer, a refill fills it again; the last row
    holds what the runner's buffer holds."""
    runner = _runner("rf_qd", "loop.budget=40", "loop.random_init=20", "loop.retrain_every=10")
    rows = [runner.step() for _ in range(40)]
    assert all(r["candidates"] == 0 for r in rows[:20])
    taken = 0
    for before, row in zip(rows[19:], rows[20:]):
        if row["mode"] == "candidate" and row["refills"] == before["refills"] and row["fallback_refills"] == before["fallback_refills"]:
            assert row["candidates"] == before["candidates"] - 1
            taken += 1
        elif row["mode"] == "recovery":
            assert row["candidates"] == before["candidates"]
    assert taken >= 5 and max(r["candidates"] for r in rows) > 1
    assert rows[-1]["candidates"] == int(jnp.sum(runner.state.candidates.mask))
    # passing_candidates: the policy's count where it chose, within the buffer it chose from
    # (refilled or not), none where it did not; 0 exactly where no candidate passed (a fallback)
    for before, row in zip(rows[19:], rows[20:]):
        passing = row["passing_candidates"]
        if row["mode"] != "candidate":
            assert passing is None or row["fallbacks"] > before["fallbacks"], row
            continue
        assert passing is not None and 0 <= passing <= runner.config.imagination.candidate_capacity
        if row["refills"] == before["refills"]:
            assert passing <= before["candidates"]
        assert (passing == 0) == (row["fallbacks"] > before["fallbacks"])
    assert all(r["passing_candidates"] is None for r in rows[:20])
    assert sum(r["passing_candidates"] or 0 for r in rows) > 0


def test_no_recompilation_inside_the_loop():
    runner = _runner("rf_qd", "loop.budget=60", "loop.random_init=20", "loop.retrain_every=10")
    for _ in range(32):  # warm-up: random steps, a first training, a refill, selections, a retrain
        runner.step()
    before = compile_count()
    refills, retrains = _counter(runner, "refills"), _counter(runner, "retrains")
    for _ in range(22):
        runner.step()
    assert _counter(runner, "retrains") > retrains  # the window holds retraining ...
    assert _counter(runner, "refills") > refills  # ... and refilling by imagination
    assert compile_count() == before


def test_the_first_recovery_compiles_nothing():
    """Recovery is often first needed thousands of evaluations in: the step that chooses has it
    traced from the first evaluation on, so that step compiles nothing."""
    runner = _runner("rf_qd", "loop.budget=16", "loop.random_init=16", "arena.radius=0.4", "seed=1")
    rows = [runner.step() for _ in range(2)]
    before = compile_count()
    while not runner.done and rows[-1]["mode"] != "recovery":
        rows.append(runner.step())
    assert rows[-1]["mode"] == "recovery" and rows[-2]["mode"] == "random"
    assert compile_count() == before


def test_retraining_compiles_nothing_after_the_first_whether_candidates_wait_or_not():
    """The first retraining meets an empty candidate buffer, the second a full one: no new program.

    (Rescoring only non-empty buffers compiled the re-prediction at the first retraining that met
    one: on the GPU after 5,000 evaluations.)
    """
    runner = _runner("rf_qd", "loop.budget=20", "loop.random_init=6")
    for _ in range(6):  # the sixth ends the random initialisation with the first retraining
        runner.step()
    assert _counter(runner, "retrains") == 1 and not np.asarray(runner.state.candidates.mask).any()
    keys = seed_step_keys(runner.state.key, runner.evaluation)  # placed as the runner's state, as in a step
    runner._refill(keys[1], np.array([True]), fallback=False)
    waiting = np.asarray(runner.state.candidates.mask)
    assert waiting.any()
    with count_compiles() as compiles:
        runner._retrain(keys[2])
        assert compiles() == 0
    rescored = runner.state.candidates
    assert (np.asarray(rescored.mask) <= waiting).all() and _counter(runner, "retrains") == 2


def _xla_runs(trace_dir: Path) -> tuple[int, set[str]]:
    """XLA programs executed in the profile under ``trace_dir``, and the jitted functions that ran them."""
    (path,) = trace_dir.glob("**/*.xplane.pb")
    names = [e.name for plane in jax.profiler.ProfileData.from_file(str(path)).planes for line in plane.lines for e in line.events]
    runs = sum(name == "CommonPjRtLoadedExecutable::ExecuteHelperOnSingleDevice" for name in names)
    return runs, {name[len("PjitFunction(") : -1] for name in names if name.startswith("PjitFunction(")}


def test_the_bookkeeping_after_the_world_is_one_dispatch(tmp_path):
    """A warm candidate step runs one XLA program after the world, ``seed_step.seed_record``, and compiles nothing."""
    runner = _runner("rf_qd", "loop.budget=30", "loop.random_init=20", "loop.retrain_every=10")
    for _ in range(24):  # past the first training (evaluation 20); the next one is at 30
        runner.step()
    execute = runner.world.execute

    def execute_then_trace(params: jax.Array) -> object:
        result = jax.block_until_ready(execute(params))
        jax.profiler.start_trace(str(tmp_path))
        return result

    runner.world.execute = execute_then_trace
    before = compile_count()
    try:
        row = runner.step()
    finally:
        jax.profiler.stop_trace()
    assert row["mode"] == "candidate" and compile_count() == before
    assert _xla_runs(tmp_path) == (1, {"seed_record"})


def test_a_warm_step_draws_its_keys_in_one_program(tmp_path):
    """The step's keys come from one jitted call, not op by op (``fold_in``, ``split``, ``unstack``)."""
    runner = _runner("rf_qd", "loop.budget=30", "loop.random_init=20", "loop.retrain_every=10")
    for _ in range(24):
        runner.step()
    jax.profiler.start_trace(str(tmp_path))
    try:
        runner.step()
    finally:
        jax.profiler.stop_trace()
    _, functions = _xla_runs(tmp_path)
    assert "seed_step_keys" in functions
    assert not {f for f in functions if "threefry" in f or f == "unstack"}, functions


def test_rf_qd_recovers_during_the_random_initialisation():
    """In a 0.4 m circle random gaits soon end near the border: RF-QD then recovers, DA-QD does not.

    Each recovery starts from a pose within beta of the unsafe set (or after a collision; not
    after a reset) and only once the archive holds an entry; the other initial steps are random gaits.
    """
    extra = ["loop.budget=16", "loop.random_init=16", "arena.radius=0.4", "arena.reset_margin=0.15", "seed=1"]
    rows = {alg: [] for alg in ("rf_qd", "da_qd")}
    for alg in rows:
        runner = _runner(alg, *extra)
        while not runner.done:
            rows[alg].append(runner.step())
    assert {r["mode"] for r in rows["da_qd"]} == {"random"}
    modes = [r["mode"] for r in rows["rf_qd"]]
    assert "recovery" in modes and "random" in modes and set(modes) == {"random", "recovery"}
    beta = load_config(overrides=TINY).arena.beta
    for before, row in zip(rows["rf_qd"], rows["rf_qd"][1:]):
        unsafe = (before["end_distance"] <= beta or before["collided"]) and not before["reset"]
        assert (row["mode"] == "recovery") == (unsafe and before["num_filled"] > 0), (before, row)
    assert rows["rf_qd"][-1]["recovery_steps"] == modes.count("recovery")


@pytest.mark.slow
def test_rf_qd_is_safer_than_the_baselines_in_a_small_circle():
    """Same seed and budget, a 0.8 m circle: RF-QD leaves it less than either baseline and is
    reset no more often (in 160 evaluations a baseline may need no reset at all)."""
    extra = ["loop.budget=160", "loop.random_init=40", "loop.retrain_every=40", "arena.radius=0.8", "arena.reset_margin=0.3"]
    final = {alg: None for alg in ("rf_qd", "da_qd", "vanilla_qd")}
    for alg in final:
        runner = _runner(alg, *extra, base=SMALL)
        while not runner.done:
            row = runner.step()
        final[alg] = row
    print({alg: {k: r[k] for k in ("steps_outside", "resets", "recovery_steps", "fallbacks", "coverage")} for alg, r in final.items()})
    for base in ("da_qd", "vanilla_qd"):
        assert final["rf_qd"]["steps_outside"] < final[base]["steps_outside"]
        assert final["rf_qd"]["resets"] <= final[base]["resets"]
    assert final["rf_qd"]["resets"] < max(final[base]["resets"] for base in ("da_qd", "vanilla_qd"))
    assert final["rf_qd"]["coverage"] > 0 and np.isfinite(final["rf_qd"]["qd_score"])


def test_room_with_columns_and_recovery_fallback_runs():
    runner = _runner(
        "rf_qd", "arena.kind=room", "arena.num_columns=5", "selection.constraint=minimal",
        "selection.safety_weight=1.0", "selection.disagreement_weight=-1.0", "selection.novelty_weight=0.0",
        "selection.fallback=recovery", "loop.budget=30", "loop.random_init=20", "loop.retrain_every=10",
    )
    rows = [runner.step() for _ in range(30)]
    last = rows[-1]
    assert last["evaluation"] == 30 and last["retrains"] == 2
    assert last["recovery_steps"] == sum(r["mode"] in ("recovery", "escape") for r in rows)
    assert last["recovery_steps"] >= last["fallbacks"]  # every fallback ran the recovery policy
    assert last["invalid"] >= last["collisions"]


def test_rf_qd_recovers_after_a_collision():
    """A column right in front of the robot: after every collided behaviour RF-QD runs a recovery move.

    From the first archive entry on, random initialisation included; nowhere else (the column
    is never within beta of the torso's end pose here). Paper Algorithm 1's recovery alone
    (``selection.escape_contact=false``): the random escape gaits would walk the robot away
    from the column before any candidate reaches it.
    """
    runner = _runner(
        "rf_qd", "arena.kind=room", "arena.columns=[[0.45, 0.0]]", "loop.budget=40", "loop.random_init=30",
        "loop.retrain_every=10", "selection.escape_contact=false", base=SMALL,
    )
    rows = [runner.step() for _ in range(40)]
    pairs = [(a, b) for a, b in zip(rows, rows[1:]) if a["num_filled"] > 0]
    followed = [(a, b) for a, b in pairs if a["collided"]]
    assert len([a for a, _ in followed if a["evaluation"] <= 30]) >= 1  # random gaits hit the column
    assert len([a for a, _ in followed if a["mode"] == "candidate"]) >= 1  # and an RF-QD candidate did
    assert all(b["mode"] == "recovery" for _, b in followed)
    assert all(b["mode"] != "recovery" for a, b in pairs if not a["collided"])


def test_a_pinned_robot_escapes_with_random_gaits():
    """Recovery moves are never archived: without ``selection.escape_contact`` the pinned robot
    repeats a failing one forever; with it a random gait follows each collided recovery move."""
    runs = {}
    for escape in ("false", "true"):
        extra = ["seed=0", "loop.random_init=50", "loop.budget=40", f"selection.escape_contact={escape}"]
        runner = _runner("rf_qd", *PINNED_ROOM, *extra)
        runs[escape] = [runner.step() for _ in range(40)]
    stuck, free = runs["false"], runs["true"]
    assert all(r["mode"] == "recovery" and r["collided"] for r in stuck[2:]) and stuck[-1]["num_filled"] == 2
    assert [r["mode"] for r in free[:4]] == ["random", "random", "recovery", "escape"]
    for a, b in zip(free, free[1:]):
        if a["mode"] == "recovery" and a["collided"]:
            assert b["mode"] == "escape"
    assert free[-1]["num_filled"] > 10 and sum(not r["collided"] for r in free) > 20
    assert free[-1]["recovery_steps"] == sum(r["mode"] in ("recovery", "escape") for r in free)


@pytest.mark.parametrize("algorithm", ["rf_qd", "naive_da_qd"])
def test_a_robot_on_its_back_is_reset_after_falling_in_a_row(algorithm: str):
    """A robot lying on its back learns nothing: after ``loop.fall_reset_after`` falls in a row it
    is put back on its feet at the start, counted as a reset, whatever the algorithm's reset rule
    (naive DA-QD's: never). With 0 it stays down, the falls in a row growing."""
    runs = {}
    for after in (3, 0):
        runner = _runner(algorithm, "loop.budget=20", "loop.random_init=20", f"loop.fall_reset_after={after}")
        first = runner.step()
        upend(runner.world)
        runs[after] = [first] + [runner.step() for _ in range(4)]
    rows, stays = runs[3], runs[0]
    assert not first["fell"] and first["valid"]
    assert [r["fell"] for r in rows] == [False, True, True, True, False]
    assert [r["falls_in_a_row"] for r in rows] == [0, 1, 2, 0, 0]
    assert [r["reset"] for r in rows] == [False, False, False, True, False]
    assert [r["fall_resets"] for r in rows] == [0, 0, 0, 1, 1] and rows[-1]["resets"] == 1
    assert rows[-1]["falls"] == 3 and rows[-1]["invalid"] == 3
    assert abs(rows[-1]["start_x"]) < 0.01 and abs(rows[-1]["start_y"]) < 0.01  # on its feet at the start
    assert all(abs(b["x"] - a["x"]) < 0.05 for a, b in zip(stays[1:], stays[2:]))  # on its back it hardly moves
    assert [r["falls_in_a_row"] for r in stays] == [0, 1, 2, 3, 4]
    assert stays[-1]["resets"] == 0 and stays[-1]["falls"] == 4


@pytest.mark.parametrize("backend", ["mujoco", pytest.param("mjx", marks=pytest.mark.slow)])
def test_non_finite_behaviours_in_a_row_leave_the_robot_and_the_safety_counters_as_they_were(backend: str):
    """Two diverged behaviours (physics steps so coarse that every gait blows up) are both logged
    invalid and counted as discarded; neither moves the robot, counts as a step outside, resets
    it nor enters the archive or the replay buffer. Two seeds in a circle: the world of
    tests/world/test_world.py's MJX check (two robots of one scene, the same physics), whose
    program MJX takes long to compile on CPU."""
    unstable = ["world.sim_dt=0.1", "world.ctrl_dt=0.1", "world.solver_iterations=1", "world.ls_iterations=1"]
    config = load_config(overrides=TINY + unstable + ["arena.radius=0.4", "loop.algorithm=vanilla_qd", f"world.backend={backend}"])
    runner = Runner(config, [0, 1])
    start = np.asarray(runner.world.poses())
    steps = [runner.step() for _ in range(2)]
    for seed in (0, 1):
        rows = [step[seed] for step in steps]
        assert [r["valid"] for r in rows] == [False, False]
        assert [r["discarded_nan"] for r in rows] == [1, 2]
        assert all(np.isnan([r["x"], r["y"], r["end_distance"]]).all() for r in rows)
        assert [(r["steps_outside"], r["resets"], r["reset"], r["falls"], r["num_filled"]) for r in rows] == [(0, 0, False, 0, 0)] * 2
    np.testing.assert_array_equal(np.asarray(runner.world.poses()), start)
    assert np.asarray(runner.state.buffer.count).tolist() == [0, 0] and (np.asarray(runner.state.buffer.num_rejected) > 0).all()
