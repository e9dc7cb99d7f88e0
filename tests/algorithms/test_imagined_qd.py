"""QD in imagination with CMA-ME emitters: the objective steers the candidates' disagreement;
the run config's emitter settings become the QD core's emitters."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.algorithms.candidates import candidates_from_imagination
from rfqd_jax.algorithms.imagined_qd import ImaginationSetup, imagined_repertoire, predict, scoring_fn
from rfqd_jax.algorithms.qd_params import CMA_OBJECTIVES, empty_repertoire
from rfqd_jax.config import load_config
from rfqd_jax.model.model_state import ModelState, init_model_state
from rfqd_jax.qd import cma_es as cma
from rfqd_jax.qd.cma_hyperparameters import cma_hyperparameters
from rfqd_jax.qd.cma_me_emitter import CMAMEEmitter, objective_values
from rfqd_jax.qd.emitter import Scores
from rfqd_jax.qd.iso_line_dd_emitter import IsoLineDDEmitter
from rfqd_jax.qd.repertoire import Repertoire, add, grid_repertoire
from rfqd_jax.qd.variation import VariationParams
from tests.helpers import compilations

SMALL = [
    "model.hidden_sizes=[32, 32]",
    "model.model_step=30",
    "repertoire.resolution=[20, 20]",
    "imagination.num_added=100000",  # never reached: every run takes max_generations
    "imagination.max_generations=30",
    "imagination.cma_emitters=2",
]
START = jnp.zeros(46)


@functools.cache
def setup(emitter: str) -> ImaginationSetup:
    return ImaginationSetup.from_config(load_config(overrides=SMALL + [f"imagination.emitter={emitter}"]))


def world(seed: int) -> tuple[Repertoire, ModelState]:
    """A randomly initialised 4-member ensemble and a real archive of 100 random genotypes it scored."""
    config = load_config(overrides=SMALL)
    model_state = init_model_state(jax.random.key(10 + seed), config.model)
    extras = {"disagreement": jnp.zeros(()), "local_end_pose": jnp.zeros((3,))}
    real = empty_repertoire(config, extras)
    genotypes = jax.random.uniform(jax.random.key(20 + seed), (100, 36))
    pred = predict(model_state, genotypes, START, setup("iso_line_dd"))
    extras = {"disagreement": pred.disagreement, "local_end_pose": pred.final_pose}
    real, _ = add(real, genotypes, pred.descriptor, pred.fitness, extras, pred.valid)
    return real, model_state


def candidate_disagreement(emitter: str, key: jax.Array, real: Repertoire, model_state: ModelState) -> np.ndarray:
    imagined, _, generations = imagined_repertoire(key, real, model_state, START, setup(emitter))
    assert int(generations) == 30
    candidates = candidates_from_imagination(imagined, real, 512)
    return np.asarray(candidates.disagreement)[np.asarray(candidates.mask)]


def test_max_disagreement_emitters_find_more_disagreement_than_min_ones() -> None:
    real, model_state = world(0)
    key = jax.random.key(3)
    high = candidate_disagreement("cma_max_disagreement", key, real, model_state)
    low = candidate_disagreement("cma_min_disagreement", key, real, model_state)
    archive = np.asarray(real.extras["disagreement"])[np.isfinite(np.asarray(real.fitnesses))]
    # Measured: candidates 3.46 (max) vs 2.27 (min); real elites 2.02 +- 0.39.
    assert len(high) > 50 and len(low) > 30
    assert high.mean() > low.mean() + 0.8
    assert high.mean() > archive.mean() + 2 * archive.std()


def test_cma_imagination_compiles_once_and_depends_only_on_its_inputs() -> None:
    real, model_state = world(0)
    other_real, other_model = world(1)
    first = candidate_disagreement("cma_max_disagreement", jax.random.key(5), real, model_state)
    compiled = compilations(imagined_repertoire)
    second = candidate_disagreement("cma_max_disagreement", jax.random.key(6), other_real, other_model)
    again = candidate_disagreement("cma_max_disagreement", jax.random.key(5), real, model_state)
    assert compilations(imagined_repertoire) == compiled
    assert not np.array_equal(first, second)
    np.testing.assert_array_equal(first, again)


def test_the_config_chooses_the_emitter_and_its_objective() -> None:
    iso = setup("iso_line_dd")
    assert iso.emitter == IsoLineDDEmitter(batch_size=200, variation=VariationParams(0.01, 0.2))
    assert (iso.num_added, iso.max_generations) == (100000, 30)
    for name, objective in CMA_OBJECTIVES.items():
        assert setup(name).emitter == CMAMEEmitter(num_emitters=2, population=50, sigma0=0.01, objective=objective)
        assert setup(name).emitter.batch_size == 100


def test_scoring_fn_is_the_prediction_with_the_archive_extras() -> None:
    real, model_state = world(0)
    genotypes = real.genotypes[:5]
    descriptors, fitnesses, valid, extras = scoring_fn(model_state, START, setup("iso_line_dd"))(genotypes)
    pred = predict(model_state, genotypes, START, setup("iso_line_dd"))
    for got, want in [(descriptors, pred.descriptor), (fitnesses, pred.fitness), (valid, pred.valid)]:
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert set(extras) == set(real.extras)
    np.testing.assert_array_equal(np.asarray(extras["local_end_pose"]), np.asarray(pred.final_pose))


def test_emitter_objectives() -> None:
    rep = grid_repertoire((2, 2), 36, -1.0, 1.0)
    rep, _ = add(rep, jnp.full((1, 36), 0.5), jnp.array([[0.3, -0.2]]), jnp.zeros(1))
    hp = cma_hyperparameters(36, 3, 0.01)
    states = jax.vmap(cma.init, in_axes=(0, None, None))(jax.random.split(jax.random.key(0), 2), rep, hp)
    descriptor = jnp.array([[0.3, -0.2], [1.3, -0.2], [0.3, 0.8], [0.0, 0.0], [1.0, 1.0], [-1.0, 0.5]])
    scores = Scores(
        descriptors=descriptor,
        fitnesses=jnp.zeros(6),
        valid=jnp.array([True, True, True, True, False, True]),
        extras={"disagreement": jnp.array([1.0, 2.0, jnp.nan, 4.0, 5.0, 6.0]), "local_end_pose": jnp.zeros((6, 3))},
    )
    d = np.asarray(states.direction)
    # Emitter 0 drew samples 0-2, emitter 1 samples 3-5; both started at the elite (0.3, -0.2).
    displacement = np.asarray(descriptor).reshape(2, 3, 2) - np.array([0.3, -0.2])
    projection = np.einsum("ebd,ed->eb", displacement, d)
    projection[1, 1] = -np.inf  # not valid
    values = {name: np.asarray(objective_values(o, states, scores)) for name, o in CMA_OBJECTIVES.items()}
    np.testing.assert_allclose(values["cma_random_direction"], projection, atol=1e-6)
    inf = np.inf
    np.testing.assert_array_equal(values["cma_max_disagreement"], [[1, 2, -inf], [4, -inf, 6]])
    np.testing.assert_array_equal(values["cma_min_disagreement"], [[-1, -2, -inf], [-4, -inf, -6]])
