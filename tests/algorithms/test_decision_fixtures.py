"""The loop's recorded decisions (``tests/fixtures/decisions/``): every algorithm still takes them.

The fixtures hold, per evaluation, what each algorithm executed and what came of it, recorded
by ``python -m tests.fixtures.record_decisions`` (whose module runs these configs here too):
seed 1 alone for 200 evaluations and seeds 0-3 in one batch for 58, MuJoCo C world,
:data:`tests.helpers.TINY` in :data:`tests.helpers.SMALL_CIRCLE`; and seed 0 of Vanilla-QD,
DA-QD and RF-QD alone for 60 evaluations in :data:`tests.helpers.PINNED_ROOM`'s columns.

What must be equal, and why:

* Vanilla-QD: every column of every log row, bit for bit, and the executed genotypes (no
  model: nothing in it rounds differently from one run to the next).
* The model-based algorithms: every decision (mode, executed genotype bit for bit, archive
  status and cell, validity, reset, every counter) and every outcome of the world (end and
  start poses, descriptor, fitness, archive summary) exactly. The genotypes are the archive's
  and the random keys' arithmetic (random draws, Iso+LineDD offspring, archive entries); the
  model only decides which one runs, so a run that decides the same executes the same bits,
  and the C world, given the same genotypes from the same state, ends on the same pose bit for
  bit: an end-pose tolerance would only hide a change of the world. Only the model's own
  output, the logged ``disagreement``, may differ, by :data:`MODEL_FIELDS` (the tolerance of
  ``tests/algorithms/test_seeds.py``: a model's arithmetic may round differently in the last
  bit on another mapping, and Adam's normalised steps carry it up). Measured on the recording machine: a second
  recording in another process reproduces every column, ``disagreement`` included, with a
  largest deviation of exactly 0. Another CPU generation rounds the trained model otherwise and
  decides otherwise after a few trainings: a model-based run must equal one recorded CPU's set
  entirely (:mod:`tests.fixtures.cpus`; the main set or one of ``tests/fixtures/cpus/``).
* A seed inside the batch of S = 4 takes the decisions it takes alone. The stored batch holds
  :data:`~tests.fixtures.record_decisions.BATCH_EVALUATIONS` = 58 evaluations per seed (it was
  recorded with a trainer whose vmapped epochs rounded with the batch size, so later decisions
  of the recorded batch parted from the runs alone at evaluations 61-89). The runner's trainer
  now maps the seeds' unbatched epochs (``model.seed_mapping: map``): a seed's weights are bit for
  bit those it gets alone whatever S, and seed 1 inside the batch of four takes all 200 decisions
  of its run alone (RF-QD, the last test; ``python -m tests.fixtures.record_decisions
  --agreement 200`` measured it for DA-QD and naive DA-QD too, ``disagreement`` equal exactly).

Time (2-core AMD EPYC, shared, 2026-12-22, ``pytest -n 0``, warm compilation cache): 91 s in
all, the four batch tests (``slow``) 42 s of it, the four runs alone 28 s, the three rooms 16 s.
"""

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from tests.fixtures.record_decisions import (
    ALGORITHMS,
    BATCH_EVALUATIONS,
    BATCH_SEEDS,
    DEFAULT_DIR,
    EVALUATIONS,
    ROOM_ALGORITHMS,
    ROOM_EVALUATIONS,
    SEED,
    config,
    load,
    record_alone,
    record_batch,
    record_room,
    run_batch,
    to_arrays,
    to_rows,
)
from tests.fixtures.cpus import assert_equals_one, sets
from tests.helpers import assert_row_matches

MODEL_BASED = ("da_qd", "naive_da_qd", "rf_qd")
MODEL_FIELDS = {"disagreement": {"rel_tol": 5e-3}}
"""The model's prediction in the log rows, as in ``tests/algorithms/test_seeds.py``."""


def _tolerances(algorithm: str) -> dict[str, dict[str, float]]:
    return {} if algorithm == "vanilla_qd" else MODEL_FIELDS


def _stored(algorithm: str) -> dict[str, dict[str, np.ndarray]]:
    return load(DEFAULT_DIR / f"{algorithm}.npz")


def _stored_sets(algorithm: str) -> dict[str, dict[str, dict[str, np.ndarray]]]:
    """The main fixture of ``algorithm`` and every other CPU's (:mod:`tests.fixtures.cpus`), by set name."""
    return {name: load(path) for name, path in sets(DEFAULT_DIR / f"{algorithm}.npz", f"decisions/{algorithm}.npz").items()}


def _assert_same_as_one_set(algorithm: str, run: str, got: dict[str, np.ndarray], tolerances: dict[str, Any], where: tuple) -> None:
    """``got`` equals the stored ``run`` of one recorded set of ``algorithm`` (Vanilla-QD has the main set only)."""
    assert_equals_one(_stored_sets(algorithm), lambda s, name: _assert_same_run(got, s[run], tolerances, (*where, name)))


def _seed(batch: dict[str, np.ndarray], seed: int) -> dict[str, np.ndarray]:
    """One seed's columns of a batch's (leading seed axis)."""
    return {k: v[BATCH_SEEDS.index(seed)] for k, v in batch.items()}


def _assert_same_run(
    got: dict[str, np.ndarray], expected: dict[str, np.ndarray], tolerances: dict[str, Any], where: tuple,
    evaluations: int | None = None,
) -> None:
    """The first ``evaluations`` (all) of two runs' columns agree: every log row field (those in
    ``tolerances`` to it, the others exactly), the executed genotypes and the cells entered.
    A failure names the first evaluation (1-based) that differs and the column."""
    count = len(expected["evaluation"]) if evaluations is None else evaluations
    missing = expected.keys() - got.keys() - {"genotype"}  # the genotypes themselves: kept for the run alone only
    assert not missing, (*where, "columns no longer logged", sorted(missing))
    # columns logged since the fixture was recorded are new outputs, not the decisions it pins
    got = {k: v for k, v in got.items() if k in expected}
    rows, expected_rows = to_rows(got), to_rows(expected)
    assert len(rows) >= count, (*where, len(rows), count)
    for i in range(count):
        assert rows[i]["mode"] == expected_rows[i]["mode"], (*where, i + 1, "mode", rows[i]["mode"], expected_rows[i]["mode"])
        for key in ("genotype_hash", "cell"):  # the decision first, then what came of it
            assert got[key][i] == expected[key][i], (*where, i + 1, key, got[key][i], expected[key][i])
        assert_row_matches(rows[i], expected_rows[i], tolerances, (*where, i + 1))
    if "genotype" in got and "genotype" in expected:
        np.testing.assert_array_equal(got["genotype"][:count], expected["genotype"][:count])


def test_the_fixtures_hold_every_algorithm_and_branch_and_agree_where_stated():
    """Shapes as recorded; the runs exercise what a rewrite of the loop must keep (resets of the
    baselines, RF-QD's recovery and fallbacks, refills and retrainings); seed 1 of the batch
    equals seed 1 alone."""
    for algorithm in ALGORITHMS:
        for name, stored in _stored_sets(algorithm).items():
            alone, batch = stored["alone"], stored["batch"]
            assert alone["mode"].shape == (EVALUATIONS,) and alone["genotype"].shape == (EVALUATIONS, 36)
            assert batch["mode"].shape == (len(BATCH_SEEDS), BATCH_EVALUATIONS)
            assert alone["evaluation"].tolist() == list(range(1, EVALUATIONS + 1))
            inside = _seed(batch, SEED)
            _assert_same_run(inside, alone, _tolerances(algorithm), (algorithm, name, "fixtures"), BATCH_EVALUATIONS)
            assert (alone["cell"] >= 0).tolist() == (alone["status"] != "not_added").tolist()
            assert alone["retrains"][-1] == (8 if algorithm in MODEL_BASED else 0)
    assert _stored("vanilla_qd")["alone"]["resets"][-1] > 0
    assert _stored("da_qd")["alone"]["resets"][-1] > 0 and _stored("naive_da_qd")["alone"]["resets"][-1] == 0
    rf = _stored("rf_qd")["alone"]
    assert set(rf["mode"].tolist()) == {"random", "recovery", "candidate"}
    assert rf["fallbacks"][-1] > 0 and rf["refills"][-1] > 0
    for algorithm in ROOM_ALGORITHMS:
        room = _stored(algorithm)["room"]
        assert room["mode"].shape == (ROOM_EVALUATIONS,)
        assert room["collisions"][-1] > 0 and not room["valid"].all()
    assert _stored("da_qd")["room"]["resets"][-1] > 0  # on collision
    assert "escape" in _stored("rf_qd")["room"]["mode"].tolist()


def test_vanilla_qd_rows_equal_the_fixture_bit_for_bit():
    _assert_same_run(record_alone("vanilla_qd"), _stored("vanilla_qd")["alone"], {}, ("vanilla_qd", "alone"))


@pytest.mark.parametrize("algorithm", MODEL_BASED)
def test_model_based_runs_take_the_recorded_decisions(algorithm):
    _assert_same_as_one_set(algorithm, "alone", record_alone(algorithm), MODEL_FIELDS, (algorithm, "alone"))


@pytest.mark.parametrize("algorithm", ROOM_ALGORITHMS)
def test_runs_in_a_room_take_the_recorded_decisions(algorithm):
    """Collisions, invalid behaviours, escapes and resets on collision (Vanilla-QD's bit for bit)."""
    _assert_same_as_one_set(algorithm, "room", record_room(algorithm), _tolerances(algorithm), (algorithm, "room"))


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_a_seed_inside_a_batch_of_four_takes_the_decisions_it_takes_alone(algorithm):
    """Seed 1 among seeds 0-3 decides as the fixture of seed 1 alone, and every seed of the
    batch as the batch's fixture (recorded: each as its run alone)."""
    batch, tolerances = record_batch(algorithm), _tolerances(algorithm)

    def same_as(s: dict[str, dict[str, np.ndarray]], name: str) -> None:
        _assert_same_run(_seed(batch, SEED), s["alone"], tolerances, (algorithm, name, "inside", SEED), BATCH_EVALUATIONS)
        for seed in BATCH_SEEDS:
            _assert_same_run(_seed(batch, seed), _seed(s["batch"], seed), tolerances, (algorithm, name, "batch", seed))

    assert_equals_one(_stored_sets(algorithm), same_as)


@pytest.mark.slow
def test_rf_qd_seed_inside_a_batch_of_four_decides_as_alone_over_the_whole_run():
    """Seed 1 among seeds 0-3 takes every one of its run alone's 200 decisions (RF-QD: selection,
    recovery, fallbacks, eight retrainings): the trainer runs each seed's epochs as the unbatched
    computation (``model.seed_mapping: map``), so the batch changes no model's rounding."""
    cfg = config("rf_qd")
    inside = run_batch(cfg, BATCH_SEEDS, EVALUATIONS)[BATCH_SEEDS.index(SEED)]
    got = to_arrays(replace(cfg, seed=SEED), inside, keep_genotypes=True)
    _assert_same_as_one_set("rf_qd", "alone", got, MODEL_FIELDS, ("rf_qd", "inside, whole run", SEED))
