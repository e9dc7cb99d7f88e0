"""MAP-Elites from resets on the real MJX hexapod: the classic, episodic baseline and ground truth."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.config import ArenaConfig, ControllerConfig, WorldConfig
from rfqd_jax.qd import map_elites
from rfqd_jax.qd.iso_line_dd_emitter import IsoLineDDEmitter
from rfqd_jax.qd.metrics import archive_stats
from rfqd_jax.qd.repertoire import num_filled
from rfqd_jax.qd.repertoire_spec import RepertoireSpec, repertoire_from_spec
from rfqd_jax.world.mjx_world import MjxBatchWorld
from rfqd_jax.world.scene import build_scene

BATCH = 32
GENERATIONS = 9  # 32 random + 9 x 32 offspring = 320 evaluations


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

    repertoire = repertoire_from_spec(RepertoireSpec(), 36)
    key = jax.random.key(0)
    init = jax.random.uniform(jax.random.fold_in(key, 0), (BATCH, 36))
    state, status = map_elites.init(jax.random.fold_in(key, 1), repertoire, init, score, IsoLineDDEmitter(BATCH))
    filled_after_init = int(num_filled(state.repertoire))
    reach_after_init = _reach(state.repertoire)
    for _ in range(GENERATIONS):
        state, status = map_elites.step(state, score)
    stats = archive_stats(state.repertoire)
    print(f"filled {int(stats.num_filled)} coverage {float(stats.coverage):.4f} qd {float(stats.qd_score):.1f}")
    # measured 2026-12-20 (AMD EPYC, AVX-512), seeds 0-4: 17-23 cells after the random batch, 59-71
    # at the end (3.1-3.7x), coverage 2.4-2.8 %; at 64 x 10 evaluations (2026-12-17, AVX2) seed 0
    # filled 111 cells, 4.44 %
    assert int(stats.num_filled) > 2 * filled_after_init
    assert float(stats.coverage) > 0.02
    # the search finds gaits that travel farther than random ones, not just shuffle (seeds 0-4:
    # 1.22-1.59x, seed 0 0.306 -> 0.398)
    assert _reach(state.repertoire) > 1.2 * reach_after_init
    assert float(stats.max_fitness) > -0.05
    assert jnp.all(jnp.isfinite(state.repertoire.genotypes[np.isfinite(np.asarray(state.repertoire.fitnesses))]))
