"""Multi-device checks, run by ``tests/test_sharding.py`` in subprocesses with fake CPU devices.

``python -m tests.sharding_checks CHECK [OUT]`` runs one check under the XLA_FLAGS its caller
set (``--xla_force_host_platform_device_count=4``) and fails with an assertion if results
on the mesh differ from results on one device; ``distributed`` writes its rows as JSON to OUT.
"""

from __future__ import annotations

import json
import math
import sys

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.algorithms.imagined_qd import ImaginationSetup, imagined_repertoire, predict
from rfqd_jax.algorithms import seed_step
from rfqd_jax.algorithms.rows import PREDICTED
from rfqd_jax.algorithms.runner import Runner
from rfqd_jax.seed_axis import take_seed
from rfqd_jax.config import Config, ConfigError, load_config
from rfqd_jax.sharding import AXIS, first_device, leading_sharding, make_mesh, mesh_from_config, process_seeds, shard_leading
from tests.helpers import SMALL_CIRCLE, TINY, assert_row_matches, compilations, compile_count

SEEDS = [0, 1, 2, 3]
MODEL_FIELDS = {
    "disagreement": {"rel_tol": 3e-2}, "candidates": {"abs_tol": 1}, "passing_candidates": {"abs_tol": 1},
    # the executed candidate's predicted end (m), from weights that round apart (check_batched_rf_qd; measured 1.0e-3 m)
    **{name: {"abs_tol": 1e-2} for name in PREDICTED},
}
"""Row fields that come from the model, with their tolerance for :func:`math.isclose` (see :func:`check_batched_rf_qd`)."""

def _config(*extra: str) -> Config:
    return load_config(overrides=TINY + SMALL_CIRCLE + list(extra))


def _assert_split(array: jax.Array, devices: int) -> None:
    """``array`` is split over ``devices`` devices on its leading axis."""
    assert array.sharding.spec == jax.sharding.PartitionSpec(AXIS), array.sharding
    shards = array.addressable_shards
    assert len({s.device for s in shards}) == devices
    assert all(s.data.shape[0] == array.shape[0] // devices for s in shards)


def _raises_config_error(fn: object, match: str) -> None:
    try:
        fn()
    except ConfigError as err:
        assert match in str(err), err
        return
    raise AssertionError(f"no ConfigError ({match})")


def check_imagination() -> None:
    """A candidate batch split over 4 devices predicts what one device does; the loop runs the same.

    Each device predicts its quarter bit for bit as one device predicts a batch of that size.
    Against one device's prediction of the whole batch the split agrees up to rounding only:
    XLA's CPU kernels may round a batch of 64 differently from four of 16 (on some CPUs they
    do not). The model is the one a real run trained, so that imagined gaits stay in the arena.
    """
    assert jax.device_count() == 4
    mesh = make_mesh(4)
    assert mesh.devices.size == 4 and make_mesh(2).devices.size == 2
    _raises_config_error(lambda: make_mesh(5), "parallel.devices: 5 requested")
    # a single run with parallel.devices=4 shards its imagination and runs the same
    rows, runners = {}, {}
    for devices in (1, 4):
        runners[devices] = Runner(_config("arena.beta=0.1", f"parallel.devices={devices}"))
        rows[devices] = [runners[devices].step() for _ in range(10)]
    assert runners[4].setup.imagination.batch_sharding is not None and rows[4][-1][0]["refills"] == 1
    assert rows[4] == rows[1]
    trained = jax.tree_util.tree_map(jnp.asarray, jax.device_get(take_seed(runners[1].state, 0)))  # on no device in particular
    model_state, real, start = trained.model_state, trained.real, trained.start_state
    config = _config("imagination.batch_size=64", "imagination.max_generations=3", "imagination.num_added=1000")
    assert mesh_from_config(config.parallel) is None  # parallel.devices defaults to 1: nothing placed
    plain, split = ImaginationSetup.from_config(config), ImaginationSetup.from_config(config, leading_sharding(mesh))
    params = jax.random.uniform(jax.random.key(1), (64, 36))
    got = predict(model_state, shard_leading(params, mesh), start, plain)
    _assert_split(got.final_pose, 4)
    blocks = [predict(model_state, params[16 * d : 16 * (d + 1)], start, plain) for d in range(4)]
    whole = predict(model_state, params, start, plain)
    joined = jax.tree_util.tree_map(lambda *quarters: jnp.concatenate(quarters), *blocks)
    for a, b, c in zip(*(jax.tree_util.tree_leaves(p) for p in (got, joined, whole))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_allclose(np.asarray(a, float), np.asarray(c, float), rtol=1e-4, atol=1e-4)
    # QD in imagination with the offspring constrained to the mesh: the same repertoire, its
    # fitnesses up to the rounding above
    ref = imagined_repertoire(jax.random.key(5), real, model_state, start, plain)
    out = imagined_repertoire(jax.random.key(5), real, model_state, start, split)
    assert int(ref[2]) == int(out[2]) == 3 and int(ref[1]) == int(out[1]) > 0
    filled = np.isfinite(np.asarray(ref[0].fitnesses))
    np.testing.assert_array_equal(filled, np.isfinite(np.asarray(out[0].fitnesses)))
    np.testing.assert_array_equal(np.asarray(ref[0].genotypes), np.asarray(out[0].genotypes))
    np.testing.assert_allclose(np.asarray(ref[0].fitnesses)[filled], np.asarray(out[0].fitnesses)[filled], rtol=1e-4, atol=1e-4)
    text = imagined_repertoire.lower(jax.random.key(5), real, model_state, start, split).as_text()
    assert "sharding_constraint" in text or "Sharding" in text


def _batched(devices: int, steps: int, *extra: str) -> tuple[Runner, list[list[dict]]]:
    runner = Runner(_config(f"parallel.devices={devices}", *extra), SEEDS)
    return runner, [runner.step() for _ in range(steps)]


def _assert_sharded_runner(runner: Runner) -> None:
    arrays = runner.state
    for leaf in (arrays.real.genotypes, arrays.buffer.inputs, arrays.candidates.params, arrays.key, arrays.last_collided):
        _assert_split(leaf, 4)
    for leaf in jax.tree_util.tree_leaves(arrays.model_state.params):
        _assert_split(leaf, 4)
    _assert_split(runner.arena.column_centres, 4)


def check_batched_vanilla() -> None:
    """Vanilla-QD, C worlds: 4 seeds split over 4 devices give the rows of one device bit for bit."""
    _raises_config_error(lambda: Runner(_config("parallel.devices=4"), [0, 1, 2]), "allowed: 1, 3")
    _raises_config_error(lambda: Runner(_config("parallel.devices=8"), SEEDS), "8 requested")
    one, expected = _batched(1, 12, "loop.algorithm=vanilla_qd")
    four, rows = _batched(4, 12, "loop.algorithm=vanilla_qd")
    assert rows == expected
    assert four.mesh is not None and one.mesh is None
    _assert_sharded_runner(four)
    np.testing.assert_array_equal(np.asarray(four.state.real.genotypes), np.asarray(one.state.real.genotypes))
    assert any(r["resets"] > 0 for r in rows[-1])  # the per-seed reset ran on the mesh


def check_batched_rf_qd() -> None:
    """RF-QD, C worlds: on 4 devices every decision and world outcome as on one; no recompilation.

    The models' weights are not bit-equal: each device runs its seed's unbatched epochs under
    ``jax.shard_map`` (``model.seed_mapping: map``), which XLA rounds differently in the last
    bits from the same loop over 4 seeds on one device, and Adam's normalised steps carry the
    bits up: measured here (jax 0.10.2, CPU), the largest weight difference is 1.6e-4 after
    the first training. The vmapped imagination of 4 seeds on one device and of one per device
    round apart too. So the predicted disagreement is compared with a relative tolerance, and
    the candidates a refill leaves in the buffer, and those of them that pass the constraint,
    give or take one (an imagined gait at the edge of a cell or of the constraint goes in or
    not by that rounding: seed 2 at evaluation 14 had 1 passing candidate on 4 devices and 2
    on one, every decision still the same); everything else exactly. The fallback is taken at
    once (``selection.refill_on_fallback=false``): with the refill, that one candidate more or
    less decides whether seed 2 refills at evaluation 14, and the runs part there.
    """
    extra = ("arena.beta=0.1", "loop.retrain_every=3", "selection.refill_on_fallback=false")
    _, expected = _batched(1, 18, *extra)
    runner, rows = _batched(4, 12, *extra)
    counters = lambda: (int(np.sum(jax.device_get(runner.state.counters.refills))), int(jax.device_get(runner.state.counters.retrains)[0]))  # noqa: E731
    refills, retrains = counters()
    before = compile_count()
    rows += [runner.step() for _ in range(6)]
    assert compile_count() == before, "recompiled after warm-up"
    assert counters()[1] > retrains and counters()[0] > refills
    _assert_sharded_runner(runner)
    for evaluation, (got, want) in enumerate(zip(rows, expected)):
        for s, (row, ref) in enumerate(zip(got, want)):
            assert_row_matches(row, ref, MODEL_FIELDS, (evaluation, s))
    modes = {r["mode"] for rs in rows for r in rs}
    assert {"random", "candidate", "recovery"} <= modes, modes


def check_batched_mjx() -> None:
    """Vanilla-QD on MJX: the per-seed data and model split over 4 devices run the behaviours, compiled once.

    Only placement, running and modes are asserted, not equality with one device: the
    behaviours are as close as differently rounded MJX programs allow, and seed 3's first
    gait (one column) is within that rounding of a foot touchdown. Measured: with one seed
    per device, as for a one-device Runner of seed 3 alone, its first behaviour ends
    7.0e-3 m (x 5.6e-3 m) from the one-device batch of 4, the MuJoCo C world and the single
    MJX world (these within 6e-6 m). The scene is the same (``tests/algorithms/test_seeds.py``);
    the C world itself ends on that branch for a 1e-5 change of the genotype's amplitudes.
    """
    extra = ("world.backend=mjx", "arena.kind=room", "arena.num_columns=1", "loop.algorithm=vanilla_qd", "loop.random_init=2")
    runner, rows = _batched(4, 1, *extra)
    before = compile_count()
    rows.append(runner.step())  # the world fed its own output data compiles nothing new
    assert compile_count() == before, "the world compiled again for its output's placement"
    rows.append(runner.step())
    _assert_split(runner.world.data.qpos, 4)
    _assert_sharded_runner(runner)
    assert [[r["mode"] for r in rs] for rs in rows] == [["random"] * 4] * 2 + [["variation"] * 4]
    assert all(math.isfinite(r["x"]) for rs in rows for r in rs)


def check_single_mjx() -> None:
    """RF-QD on MJX, one robot, its imagination split over 4 devices: each step's bookkeeping compiles once.

    The MJX world returns arrays committed to its device. Before the runner placed its own
    arrays alike (``Runner.place``), the first refill met them beside the mesh-split
    imagination and stopped ("incompatible devices"); on one device the record step
    compiled three times (fresh arrays, committed ones, the first candidate's).
    """
    runner = Runner(_config("world.backend=mjx", "arena.beta=0.1", "parallel.devices=4"))
    rows = [runner.step()[0] for _ in range(10)]
    modes = [r["mode"] for r in rows]
    # after the 8 random gaits a refill, and the first step after them may be a recovery move:
    # under jax 0.11.2 the 8th gait ends 0.097 m inside the border, within arena.beta = 0.1 of it
    assert modes[:8] == ["random"] * 8 and "candidate" in modes[8:] and int(runner.state.counters.refills[0]) >= 1
    assert compilations(seed_step.seed_record) == 1
    assert runner.state.real.genotypes.sharding == first_device()
    assert all(math.isfinite(r["x"]) for r in rows)


def check_distributed(out: str) -> None:
    """One process of a 2-process ``jax.distributed`` job: its 2 seeds over its 2 devices, rows to ``out``."""
    config = _config("loop.algorithm=vanilla_qd", "parallel.devices=0", "parallel.distributed=true")
    runner = Runner(config, SEEDS)
    assert jax.process_count() == 2 and jax.device_count() == 4 and jax.local_device_count() == 2
    assert runner.seeds == process_seeds(SEEDS) == SEEDS[2 * jax.process_index() : 2 * jax.process_index() + 2]
    _assert_split(runner.state.real.genotypes, 2)
    rows = [runner.step() for _ in range(10)]
    with open(out, "w") as fh:
        json.dump(rows, fh)


if __name__ == "__main__":
    name = sys.argv[1]
    globals()[f"check_{name}"](*sys.argv[2:])
    print(f"ok {name}")
