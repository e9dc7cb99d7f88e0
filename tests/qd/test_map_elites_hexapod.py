"""MAP-Elites from resets on the real MJX hexapod: the classic, episodic baseline and ground truth."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.config import ArenaConfig, ControllerConfig, RepertoireConfig, WorldConfig
from rfqd_jax.qd import map_elites
from rfqd_jax.qd.metrics import archive_stats
from rfqd_jax.qd.repertoire import num_filled, repertoire_from_config
from rfqd_jax.world.mjx_world import MjxBatchWorld
from rfqd_jax.world.scene import build_scene

BATCH = 64
GENERATIONS = 9  # 64 random + 9 x 64 offspring = 640 evaluations


def _reach(repertoire) -> float:
    """The largest descriptor norm among the filled cells: how far the farthest elite travelled."""
    desc = np.asarray(repertoire.descriptors)[np.isfinite(np.asarray(repertoire.fitnesses))]
    return float(np.linalg.norm(desc, axis=1).max())


@pytest.mark.slow
def test_map_elites_fills_a_real_archive_from_resets():
    world_cfg = WorldConfig()
    world = MjxBatchWorld(build_scene(world_cfg, ArenaConfig()), world_cfg, ControllerConfig())

    def score(params):
        result = world.evaluate_from_reset(params)
        return result.descriptor, result.fitness, result.valid, {}

    repertoire = repertoire_from_config(RepertoireConfig(), 36)
    key = jax.random.key(0)
    init = jax.random.uniform(jax.random.fold_in(key, 0), (BATCH, 36))
    state, status = map_elites.init(repertoire, init, score, BATCH)
    filled_after_init = int(num_filled(state.repertoire))
    reach_after_init = _reach(state.repertoire)
    for gen in range(GENERATIONS):
        state, status = map_elites.step(state, jax.random.fold_in(key, gen + 1), score)
    stats = archive_stats(state.repertoire)
    print(f"filled {int(stats.num_filled)} coverage {float(stats.coverage):.4f} qd {float(stats.qd_score):.1f}")
    # measured 2026-12-13 (Intel CPU, seed 0): 106 cells filled, coverage 4.24 %, QD-score 256.1 (960 evaluations: 131,
    # 5.24 %, 327.4); 2026-12-17 (AMD EPYC, AVX2): 111, 4.44 %, 254.7
    assert int(stats.num_filled) > 2 * filled_after_init
    assert float(stats.coverage) > 0.03
    # the search finds gaits that travel farther than random ones, not just shuffle (AVX2 CPU:
    # 0.307 after the random batch, 0.401 at the end)
    assert _reach(state.repertoire) > 1.2 * reach_after_init
    assert float(stats.max_fitness) > -0.05
    assert jnp.all(jnp.isfinite(state.repertoire.genotypes[np.isfinite(np.asarray(state.repertoire.fitnesses))]))
