"""Novelty against the real archive: the block shortcut of ``qd.novelty`` against one top-k over all cells.

Selection computes, every real step, the novelty of all C buffered candidates: the mean distance
to the k nearest of the archive's N filled cells. ``qd.novelty`` runs its top-k over the k
nearest blocks of ~sqrt(N / k) cells only (exact, see its docstring); ``all cells`` here is
the plain formulation, a top-k over the (C, N) distance matrix. Both run side by side on the
same archive (a 50 x 50 grid, ``--filled`` of it holding random elites) and are checked equal.
Median of ``--steps`` timed calls after a compiling warm-up.

    python benchmarks/novelty.py --out benchmarks/results/novelty_cpu.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from harness import write_results

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from rfqd_jax import qd  # noqa: E402
from rfqd_jax.config import RepertoireConfig  # noqa: E402
from selection import random_archive  # noqa: E402


def all_cells_novelty(repertoire: qd.Repertoire, queries: jax.Array, k: int) -> jax.Array:
    """(Q,) mean distance to the k nearest filled cells by one top-k over all N cells."""
    filled = qd.is_filled(repertoire)
    diff = queries[:, None, :] - repertoire.descriptors[None, :, :]
    distances = jnp.where(filled[None, :], jnp.sqrt(jnp.sum(diff * diff, axis=-1)), jnp.inf)
    nearest = -jax.lax.top_k(-distances, k)[0]
    used = jnp.minimum(jnp.sum(filled, dtype=jnp.int32), k)
    total = jnp.sum(jnp.where(jnp.isfinite(nearest), nearest, 0.0), axis=-1)
    return jnp.where(used > 0, total / jnp.maximum(used, 1), jnp.inf)


def _median_ms(fn: Callable[[], jax.Array], steps: int) -> float:
    fn().block_until_ready()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        fn().block_until_ready()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--capacities", type=int, nargs="+", default=[64, 512, 4096])
    parser.add_argument("--filled", type=float, nargs="+", default=[0.1, 0.5, 1.0])
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--novelty-k", type=int, default=RepertoireConfig().novelty_k)
    parser.add_argument("--out", default=None, help="JSON output path")
    args = parser.parse_args()
    k = args.novelty_k
    blocks = jax.jit(qd.novelty, static_argnames="k")
    plain = jax.jit(all_cells_novelty, static_argnames="k")
    rows = []
    for filled in args.filled:
        real = random_archive(jax.random.PRNGKey(1), filled)
        for capacity in args.capacities:
            queries = jax.random.uniform(jax.random.PRNGKey(capacity), (capacity, 2), minval=-1.5, maxval=1.5)
            diff = np.max(np.abs(np.asarray(blocks(real, queries, k=k)) - np.asarray(plain(real, queries, k=k))))
            rows.append({
                "capacity": capacity,
                "filled_cells": int(qd.num_filled(real)),
                "blocks_ms": _median_ms(lambda: blocks(real, queries, k=k), args.steps),
                "all_cells_ms": _median_ms(lambda: plain(real, queries, k=k), args.steps),
                "max_abs_difference": float(diff),
            })
    print(f"device: {jax.devices()[0]}, k = {k}")
    print("| candidates C | filled cells | blocks ms | all cells ms | all cells / blocks | max abs difference |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(
            f"| {r['capacity']:,} | {r['filled_cells']:,} | {r['blocks_ms']:.3f} | {r['all_cells_ms']:.3f} "
            f"| {r['all_cells_ms'] / r['blocks_ms']:.2f}x | {r['max_abs_difference']:.1e} |"
        )
    if args.out:
        write_results(args.out, rows, novelty_k=k)


if __name__ == "__main__":
    main()
