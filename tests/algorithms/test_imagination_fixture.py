"""QD in imagination on a trained model still gives its recorded repertoires, bit for bit.

``tests/fixtures/imagination.npz`` (:mod:`tests.fixtures.record_imagination`) holds a real run's
repertoire, trained ensemble and start state, and for every ``imagination.emitter`` the
imagined repertoire, the additions, the generations and the candidates taken from it. All of
them are the archive's and the random keys' arithmetic on the model's predictions in one
process on the CPU, so they must be equal exactly: a different random draw, generation count,
ranking or restart shows as a changed genotype or a changed cell. Another CPU generation rounds the
model's predictions otherwise: an emitter's outputs must equal one recorded CPU's set entirely
(:mod:`tests.fixtures.cpus`).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.fixtures import record_imagination as fixture
from tests.fixtures.cpus import assert_equals_one, sets


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with np.load(fixture.PATH, allow_pickle=False) as data:
        return dict(data)


@pytest.fixture(scope="module")
def recorded_outputs(recorded: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """Every recorded set's emitter outputs, by set name (the main file's first)."""
    out = {}
    for name, path in sets(fixture.PATH, "imagination.npz").items():
        if path == fixture.PATH:
            out[name] = {k: v for k, v in recorded.items() if not k.startswith("input.")}
        else:
            with np.load(path, allow_pickle=False) as data:
                out[name] = dict(data)
    return out


@pytest.fixture(scope="module")
def imagined(recorded: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return fixture.imagine_all(*fixture.load_inputs(recorded))


@pytest.mark.parametrize("emitter", fixture.EMITTERS)
def test_imagination_reproduces_the_recorded_repertoire_and_candidates(
    emitter: str, recorded: dict[str, np.ndarray], recorded_outputs: dict[str, dict[str, np.ndarray]],
    imagined: dict[str, np.ndarray],
) -> None:
    def same_as(outputs: dict[str, np.ndarray], where: str) -> None:
        names = [k for k in outputs if k.startswith(f"{emitter}.")]
        assert len(names) == 13 and set(names) == {k for k in imagined if k.startswith(f"{emitter}.")}, where
        for name in names:
            np.testing.assert_array_equal(imagined[name], outputs[name], err_msg=f"{where}: {name}")

    assert_equals_one(recorded_outputs, same_as)
    # the recorded run did imagine: new elites became candidates, and runs stopped either way
    assert recorded[f"{emitter}.candidates.mask"].sum() >= 3
    filled = np.isfinite(recorded[f"{emitter}.fitnesses"]).sum()
    assert filled > np.isfinite(recorded["input.fitnesses"]).sum()


def test_the_recorded_runs_stop_by_both_rules(recorded: dict[str, np.ndarray]) -> None:
    cfg = fixture.config().imagination
    stops = {e: (int(recorded[f"{e}.added"]), int(recorded[f"{e}.generations"])) for e in fixture.EMITTERS}
    assert stops["iso_line_dd"] == (6, cfg.max_generations) and stops["cma_random_direction"][1] == cfg.max_generations
    assert stops["cma_max_disagreement"] == (8, 5) and stops["cma_min_disagreement"] == (8, 4)
    assert cfg.num_added == 8
