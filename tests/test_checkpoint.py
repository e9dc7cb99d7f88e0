"""Checkpoints: exact continuation, damaged checkpoints detected, config changes refused."""

import json
from pathlib import Path

import numpy as np
import pytest

from rfqd_jax.algorithms.run_state import RunState
from rfqd_jax.algorithms.runner import Runner
from rfqd_jax import checkpoint
from rfqd_jax.checkpoint import CheckpointError, RunCheckpoints
from rfqd_jax.config import load_config
from rfqd_jax.run_log import read_metrics
from rfqd_jax.torso_path import decode_path
from rfqd_jax.train import run
from rfqd_jax.world.base import PATH_POINTS
from tests.helpers import SMALL_CIRCLE, TINY, upend


def _runner(*extra: str) -> Runner:
    return Runner(load_config(overrides=TINY + list(extra)))


def _saved_at_12(runner: Runner, tmp_path: Path) -> tuple[RunCheckpoints, list]:
    """``runner`` checkpointed at evaluation 12, and the rows of its next 8 steps."""
    for _ in range(12):
        runner.step()
    store = RunCheckpoints(tmp_path, keep=2)
    store.save(runner)
    return store, [runner.step() for _ in range(8)]


def _saved_at_1(tmp_path: Path) -> RunCheckpoints:
    """A run of :data:`TINY` checkpointed after its first evaluation."""
    runner = _runner()
    runner.step()
    store = RunCheckpoints(tmp_path, keep=1)
    store.save(runner)
    return store


def test_restore_continues_exactly(tmp_path: Path):
    runner = _runner()
    store, expected = _saved_at_12(runner, tmp_path)
    fresh = _runner()
    assert store.restore(fresh).evaluation == 12
    assert [fresh.step() for _ in range(8)] == expected
    np.testing.assert_array_equal(np.asarray(fresh.state.real.genotypes), np.asarray(runner.state.real.genotypes))


def test_a_run_resumed_between_falls_resets_the_fallen_robot_as_the_uninterrupted_one(tmp_path: Path):
    """The falls in a row are run state: saved after two of three, the resumed run resets at the third."""
    runner = _runner("loop.fall_reset_after=3")
    runner.step()
    upend(runner.world)
    runner.step()
    runner.step()
    store = RunCheckpoints(tmp_path, keep=1)
    store.save(runner)
    expected = [runner.step() for _ in range(3)]
    fresh = _runner("loop.fall_reset_after=3")
    store.restore(fresh)
    assert [fresh.step() for _ in range(3)] == expected
    assert [r[0]["reset"] for r in expected] == [True, False, False] and expected[0][0]["fall_resets"] == 1


@pytest.mark.parametrize("capacity", [100, 4000])  # a ring that has wrapped; one filled from slot 0 up to 360
def test_only_the_filled_replay_slots_are_saved_and_restore_refills_the_rest(tmp_path: Path, capacity: int):
    runner = _runner(f"model.replay_capacity={capacity}")
    store, expected = _saved_at_12(runner, tmp_path)
    meta = json.loads((tmp_path / "checkpoints" / "12" / "meta" / "metadata").read_text())
    assert meta["buffer_rows"] == min(12 * 30, capacity)  # 30 transitions a behaviour (model step 10)
    fresh = _runner(f"model.replay_capacity={capacity}")
    fresh.step()  # a restore overwrites every slot, filled ones or not
    store.restore(fresh)
    assert fresh.state.buffer.inputs.shape[1] == capacity
    assert int(np.asarray(fresh.state.buffer.valid).sum()) == min(12 * 30, capacity)
    np.testing.assert_array_equal(np.asarray(fresh.state.buffer.insertion_index)[0, 360:], -1)
    assert [fresh.step() for _ in range(8)] == expected


def test_damaged_newest_checkpoint_falls_back_to_the_previous(tmp_path: Path):
    runner = _runner()
    store = RunCheckpoints(tmp_path, keep=3)
    for _ in range(5):
        runner.step()
    store.save(runner)
    for _ in range(5):
        runner.step()
    store.save(runner)
    assert store.steps() == [5, 10]
    newest = tmp_path / "checkpoints" / "10"
    victim = max((p for p in newest.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    data = bytearray(victim.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)
    victim.write_bytes(bytes(data))
    fresh = _runner()
    restored = store.restore(fresh)
    assert restored.evaluation == 5 and restored.skipped == [10]
    assert fresh.evaluation == 5 and int(fresh.state.counters.evaluations[0]) == 5


def test_resume_with_another_config_is_refused(tmp_path: Path):
    store = _saved_at_1(tmp_path)
    other = _runner("selection.novelty_weight=0.5")
    with pytest.raises(CheckpointError, match="selection.novelty_weight"):
        store.restore(other)
    assert store.restore(other, allow_config_change=True).evaluation == 1


def test_a_config_change_that_resizes_the_run_state_is_refused_even_when_allowed(tmp_path: Path):
    store = _saved_at_1(tmp_path)
    wider = _runner("model.hidden_sizes=[32, 32]")
    with pytest.raises(CheckpointError, match=r"of shape \(.*16.*\), this config's run state \(.*32.*\) \(config changed: model.hidden_sizes\)"):
        store.restore(wider, allow_config_change=True)


@pytest.mark.parametrize(
    ("saved", "resumed", "refusal"),
    [(4000, 2000, None), (4000, 300, r"holds \['state'\]\.buffer\.inputs of shape \(1, 360, "), (100, 200, "model.replay_capacity cannot become 200")],
)
def test_the_replay_capacity_may_change_only_before_the_ring_wraps(tmp_path: Path, saved: int, resumed: int, refusal: str | None):
    """12 behaviours put 360 transitions in the ring: they fit 4,000 and 2,000 slots alike, not 300
    (the saved rows do not fit); 100 has wrapped (the slots would not match)."""
    runner = _runner(f"model.replay_capacity={saved}")
    store, _ = _saved_at_12(runner, tmp_path)
    other = _runner(f"model.replay_capacity={resumed}")
    if refusal is None:
        assert store.restore(other, allow_config_change=True).evaluation == 12
        assert other.state.buffer.inputs.shape[1] == resumed
        np.testing.assert_array_equal(
            np.asarray(other.state.buffer.inputs)[:, :360], np.asarray(runner.state.buffer.inputs)[:, :360]
        )
    else:
        with pytest.raises(CheckpointError, match=refusal):
            store.restore(other, allow_config_change=True)


def _saved_before(section: str, key: str, tmp_path: Path, monkeypatch) -> RunCheckpoints:
    """A :data:`TINY` run checkpointed after one evaluation as a version before ``section.key``
    existed would have written it."""
    runner = _runner()
    runner.step()
    written = checkpoint._python_state

    def without_the_key(r):
        state = written(r)
        del state["config"][section][key]
        return state

    monkeypatch.setattr(checkpoint, "_python_state", without_the_key)
    store = RunCheckpoints(tmp_path, keep=1)
    store.save(runner)
    monkeypatch.undo()
    return store


def test_a_checkpoint_older_than_a_config_key_resumes_with_its_default(tmp_path: Path, monkeypatch):
    """A checkpoint written before ``selection.risk`` existed resumes (its default, ``mean``, is the
    behaviour before it); setting another measure is a change, named."""
    store = _saved_before("selection", "risk", tmp_path, monkeypatch)
    resumed = _runner()
    assert store.restore(resumed).evaluation == 1
    with pytest.raises(CheckpointError, match=r"changed: selection.risk\)"):
        store.restore(_runner("selection.risk=lcb"))


def test_a_checkpoint_older_than_the_refill_resumes_as_it_began_only_with_it_off(tmp_path: Path, monkeypatch):
    """Runs begun before ``selection.refill_on_fallback`` took the fallback at once: the default
    (true) is a change for them, named; ``selection.refill_on_fallback=false`` resumes them exactly."""
    store = _saved_before("selection", "refill_on_fallback", tmp_path, monkeypatch)
    with pytest.raises(CheckpointError, match=r"changed: selection.refill_on_fallback\)"):
        store.restore(_runner())
    resumed = _runner("selection.refill_on_fallback=false")
    assert store.restore(resumed).evaluation == 1


def test_a_checkpoint_older_than_the_fall_reset_resumes_as_it_began_only_with_it_off(tmp_path: Path, monkeypatch):
    """Runs begun before ``loop.fall_reset_after`` never reset a fallen robot: the default (3) is
    a change for them, named; ``loop.fall_reset_after=0`` resumes them as they were begun."""
    store = _saved_before("loop", "fall_reset_after", tmp_path, monkeypatch)
    with pytest.raises(CheckpointError, match=r"changed: loop.fall_reset_after\)"):
        store.restore(_runner())
    resumed = _runner("loop.fall_reset_after=0")
    assert store.restore(resumed).evaluation == 1


def test_a_finished_run_resumed_with_a_larger_budget_goes_on_as_one_begun_with_it(tmp_path: Path):
    short = _runner("loop.budget=12", "loop.log_every=3")
    for _ in range(12):
        short.step()
    assert short.done
    store = RunCheckpoints(tmp_path, keep=1)
    store.save(short)
    longer = _runner("loop.budget=20", "loop.checkpoint_every=7")
    assert store.restore(longer).evaluation == 12 and not longer.done
    reference = _runner("loop.budget=20")
    rows = [reference.step() for _ in range(20)][12:]
    assert [longer.step() for _ in range(8)] == rows and longer.done
    with pytest.raises(CheckpointError, match="more than loop.budget=10: a budget can be raised on resume, not lowered"):
        store.restore(_runner("loop.budget=10"))


def test_no_checkpoint_is_an_error(tmp_path: Path):
    with pytest.raises(CheckpointError, match="no intact checkpoint"):
        RunCheckpoints(tmp_path, keep=1).restore(_runner())


def _batched(*extra: str, seeds: tuple[int, ...] = (0, 1)) -> Runner:
    return Runner(load_config(overrides=TINY + ["arena.radius=0.4", *extra]), list(seeds))


def test_batched_restore_continues_exactly(tmp_path: Path):
    """Stacked arrays, per-seed counters and worlds: the resumed seeds go on as the uninterrupted ones."""
    runner = _batched()
    store, expected = _saved_at_12(runner, tmp_path)
    fresh = _batched()
    assert store.restore(fresh).evaluation == 12
    assert np.asarray(fresh.state.counters.evaluations).tolist() == [12, 12]
    assert [fresh.step() for _ in range(8)] == expected
    assert expected[-1][0]["resets"] + expected[-1][0]["recovery_steps"] > 0  # the worlds' states mattered
    np.testing.assert_array_equal(np.asarray(fresh.state.real.genotypes), np.asarray(runner.state.real.genotypes))
    np.testing.assert_array_equal(np.asarray(fresh.world.poses()), np.asarray(runner.world.poses()))


MJX = ["world.backend=mjx", "arena.kind=room", "arena.num_columns=1", "loop.algorithm=vanilla_qd", "loop.random_init=2"]
"""The MJX runner of tests/algorithms/test_seeds.py (:data:`TINY`, seeds 0 and 1, a room with
one seeded column each): the same programs, which MJX takes long to compile on CPU, so that
one of the two tests loads them from the persistent cache."""


@pytest.mark.slow
def test_an_mjx_run_restores_and_continues_exactly(tmp_path: Path):
    """The MJX data, size-zero leaves included (orbax saves none), round-trips through a checkpoint.

    Two seeds, so that the per-seed MJX data and scenes are stacked; what a single run's
    checkpoint adds is the same on either backend (:func:`test_restore_continues_exactly`).
    """
    def make() -> Runner:
        return Runner(load_config(overrides=TINY + MJX), [0, 1])

    runner = make()
    for _ in range(4):
        runner.step()
    store = RunCheckpoints(tmp_path, keep=1)
    store.save(runner)
    expected = [runner.step() for _ in range(3)]
    fresh = make()
    assert store.restore(fresh).evaluation == 4
    assert [fresh.step() for _ in range(3)] == expected
    np.testing.assert_array_equal(np.asarray(fresh.world.poses()), np.asarray(runner.world.poses()))
    saved = runner.world.get_state()["mjx_data"]
    assert "qpos" in saved and "act" not in saved  # size zero: the hexapod has no actuator states
    with pytest.raises(ValueError, match=r"missing \['qpos'\]"):
        fresh.world.set_state({"mjx_data": {k: v for k, v in saved.items() if k != "qpos"}})


def test_a_checkpoint_of_other_seeds_is_refused(tmp_path: Path):
    runner = _batched()
    runner.step()
    store = RunCheckpoints(tmp_path / "batched", keep=1)
    store.save(runner)
    with pytest.raises(CheckpointError, match=r"holds seeds \[0, 1\], not \[0, 2\]"):
        store.restore(_batched(seeds=(0, 2)))
    with pytest.raises(CheckpointError, match=r"holds seeds \[0, 1\], not \[0\]"):
        store.restore(_runner("arena.radius=0.4"))


def test_a_checkpoint_of_the_earlier_format_is_refused_with_what_to_do(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """rfqd_jax 0.1 kept the counters in the checkpoint's JSON side: such a checkpoint is refused in one line."""
    runner = _runner()
    runner.step()
    written = checkpoint._python_state
    monkeypatch.setattr(checkpoint, "_python_state", lambda r: {**written(r), "counters": {"evaluations": 1}})
    store = RunCheckpoints(tmp_path, keep=1)
    store.save(runner)
    monkeypatch.undo()
    with pytest.raises(CheckpointError, match=r"checkpoint 1 was written by rfqd_jax 0.1, .*pip install 'rfqd_jax<0.2'"):
        store.restore(_runner())


def test_damaged_counters_are_detected(tmp_path: Path):
    """The JSON side is digested too: an edited setting is not silently loaded."""
    runner = _batched()
    runner.step()
    store = RunCheckpoints(tmp_path, keep=1)
    store.save(runner)
    meta = tmp_path / "checkpoints" / "1" / "meta" / "metadata"
    edited = meta.read_text().replace('"budget": ', '"budget": 1', 1)
    assert edited != meta.read_text()
    meta.write_text(edited)
    with pytest.raises(CheckpointError, match=r"no intact checkpoint to resume from \(damaged: \[1\]\)"):
        store.restore(_batched())


def test_a_checkpoint_of_another_versions_state_is_refused_by_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Intact files that do not hold this version's state (here one leaf fewer, as written before
    ``recovery_collided`` existed) are refused as such, not reported damaged."""
    import flax.serialization

    runner = _runner("arena.radius=0.4")
    runner.step()
    save_as = checkpoint._to_saveable

    def older(state: RunState, world_state: dict, rows: int) -> dict:
        saved = save_as(state, world_state, rows)
        tree = flax.serialization.to_state_dict(saved["state"])
        tree.pop("recovery_collided")
        return {**saved, "state": tree}

    monkeypatch.setattr(checkpoint, "_to_saveable", older)
    store = RunCheckpoints(tmp_path, keep=1)
    store.save(runner)
    monkeypatch.undo()
    with pytest.raises(CheckpointError, match="checkpoint 1 is intact but holds another version's run state"):
        store.restore(_runner("arena.radius=0.4"))


def test_the_torso_paths_of_a_resumed_run_are_logged_as_the_uninterrupted_runs(tmp_path: Path):
    """metrics.csv's ``path`` column: every row's path runs from the start to the end pose that row
    logs, and a run cut at evaluation 9 and resumed writes the file byte for byte as one never cut."""

    def go(name: str, budget: int, resume: bool = False) -> Path:
        config = load_config(overrides=TINY + SMALL_CIRCLE + [f"loop.budget={budget}", f"loop.run_dir={tmp_path / name}"])
        return run(config, progress=False, resume=resume)

    reference = go("reference", 12)
    go("cut", 9)
    resumed = go("cut", 12, resume=True)
    assert (resumed / "metrics.csv").read_bytes() == (reference / "metrics.csv").read_bytes()
    rows = read_metrics(resumed)
    assert len(rows) == 12 and {"random", "recovery"} <= {r["mode"] for r in rows}
    for row in rows:
        path = decode_path(row["path"])
        assert path.shape == (PATH_POINTS, 2)
        np.testing.assert_array_equal(path[0], np.float32([row["start_x"], row["start_y"]]))
        np.testing.assert_array_equal(path[-1], np.float32([row["x"], row["y"]]))
    # each behaviour starts where the one before it ended, or at the origin after a reset
    for before, after in zip(rows, rows[1:]):
        start = decode_path(after["path"])[0]
        expected = np.zeros(2) if before["reset"] else decode_path(before["path"])[-1]
        assert np.linalg.norm(start - expected) < 0.05


def _same_run_files(run_dir: Path, reference: Path) -> None:
    """``metrics.csv`` byte for byte and every array of ``archive.npz`` as the reference run's."""
    assert (run_dir / "metrics.csv").read_bytes() == (reference / "metrics.csv").read_bytes()
    a, b = np.load(run_dir / "archive.npz"), np.load(reference / "archive.npz")
    assert a.files == b.files
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key])


def test_a_damaged_regular_checkpoint_is_set_aside_and_saved_again(reliability_run: Path, tmp_path: Path, capsys):
    """Checkpoint 40 of a finished run damaged (16 bytes of an array file; then, once saved
    again, its metadata cut short): each resume goes on from 35, saves 40 anew and ends as
    the uninterrupted run; the damaged ones are kept as 40.damaged and 40.damaged.1."""
    import shutil

    from rfqd_jax.train import main

    run_dir = tmp_path / "run"
    shutil.copytree(reliability_run, run_dir)
    last = run_dir / "checkpoints" / "40"
    for damage, aside in (("state", "40.damaged"), ("meta", "40.damaged.1")):
        # stopped after its last checkpoint, before its results: a resume restores it (a finished one is only answered)
        (run_dir / "archive.npz").unlink()
        if damage == "state":
            victim = max((p for p in (last / "state").rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
            data = bytearray(victim.read_bytes())
            data[len(data) // 2 : len(data) // 2 + 16] = bytes(16)
            victim.write_bytes(bytes(data))
        else:
            meta = last / "meta" / "metadata"
            meta.write_bytes(meta.read_bytes()[:40])
        assert main(["--resume", str(run_dir)]) == 0
        out = capsys.readouterr().out
        assert "checkpoint 40 is damaged" in out and f"moved to {run_dir.absolute() / 'checkpoints' / aside}" in out
        assert "resuming" in out and "at evaluation 35" in out
        assert (run_dir / "checkpoints" / aside / "state").is_dir()
        assert RunCheckpoints(run_dir, keep=3).steps() == [30, 35, 40]
        _same_run_files(run_dir, reliability_run)
