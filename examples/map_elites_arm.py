"""MAP-Elites with the QD core on a toy task: a planar robot arm.

What it shows: the pieces of :mod:`rfqd_jax.qd` without any robot or model. A genotype
(G,) in [0, 1]^G gives the G joint angles of a planar arm of total length 1; the
descriptor is where its hand ends, (x, y) in [-1, 1]^2, and the fitness asks for a smooth
arm, ``-std(angles)`` in [-pi, 0]. A grid repertoire over the hand position, the Iso+LineDD
emitter (:class:`~rfqd_jax.qd.IsoLineDDEmitter`) and ``map_elites.run`` (generations under one
jitted ``lax.scan``) fill it; any other emitter (e.g. :class:`~rfqd_jax.qd.CMAMEEmitter`) runs
the same way.

Run it (about 10 s on a 2-core CPU, most of it compilation)::

    python examples/map_elites_arm.py
    python examples/map_elites_arm.py --joints 12 --generations 400 --batch 256

It prints the QD-score and coverage as they rise, and returns them from :func:`main`.
"""

from __future__ import annotations

import argparse
import math

import jax
import jax.numpy as jnp

from rfqd_jax import qd


def arm(genotypes: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, dict]:
    """Score genotypes (B, G): descriptors (B, 2), fitnesses (B,), valid (B,), no extras.

    This is the :data:`rfqd_jax.qd.ScoringFn` contract: pure JAX, so MAP-Elites can trace it.
    """
    angles = (genotypes - 0.5) * 2.0 * math.pi  # (B, G) in [-pi, pi]
    headings = jnp.cumsum(angles, axis=-1)  # each link's absolute angle
    link = 1.0 / genotypes.shape[-1]
    hand = link * jnp.stack([jnp.cos(headings).sum(-1), jnp.sin(headings).sum(-1)], axis=-1)
    fitness = -jnp.std(angles, axis=-1)
    return hand, fitness, jnp.all(jnp.isfinite(genotypes), axis=-1), {}


def main(argv: list[str] | None = None) -> dict[str, list[float]]:
    """Run MAP-Elites and return the per-generation ``qd_score``, ``coverage`` and ``max_fitness``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--joints", type=int, default=8, help="genes G = joints of the arm (default 8)")
    parser.add_argument("--cells", type=int, default=32, help="grid cells per descriptor axis (default 32)")
    parser.add_argument("--init", type=int, default=64, help="random genotypes to start from (default 64)")
    parser.add_argument("--batch", type=int, default=128, help="offspring per generation (default 128)")
    parser.add_argument("--generations", type=int, default=100, help="generations (default 100)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    key_init, key_emitter = jax.random.split(jax.random.key(args.seed))
    repertoire = qd.grid_repertoire((args.cells, args.cells), args.joints, lower=-1.0, upper=1.0)
    genotypes = jax.random.uniform(key_init, (args.init, args.joints))
    emitter = qd.IsoLineDDEmitter(batch_size=args.batch, variation=qd.VariationParams(iso_sigma=0.01, line_sigma=0.2))
    state, _ = qd.init(key_emitter, repertoire, genotypes, arm, emitter)
    start = qd.archive_stats(state.repertoire)
    print(f"initial   QD-score {float(start.qd_score):8.2f}  coverage {float(start.coverage):.3f}")

    # `arm` is passed as the same function object every time: run() compiles once for it.
    state, log = qd.run(state, arm, args.generations)
    stats = jax.device_get(log.stats)
    every = max(1, args.generations // 5)
    for g in range(every - 1, args.generations, every):
        print(
            f"gen {g + 1:5d} QD-score {stats.qd_score[g]:8.2f}  coverage {stats.coverage[g]:.3f}"
            f"  best fitness {stats.max_fitness[g]:.3f}"
        )
    return {
        "qd_score": [float(start.qd_score), *map(float, stats.qd_score)],
        "coverage": [float(start.coverage), *map(float, stats.coverage)],
        "max_fitness": [float(start.max_fitness), *map(float, stats.max_fitness)],
    }


if __name__ == "__main__":
    main()
