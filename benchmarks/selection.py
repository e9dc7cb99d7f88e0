"""Selection policy latency: one real step's choice from a candidate buffer of C slots.

Times what the runner's choice (:func:`rfqd_jax.algorithms.step.choose`) does per real step in
RF-QD once the buffer holds candidates: one call of
:func:`rfqd_jax.algorithms.candidates.choose` (novelty of the C predicted descriptors
against the real archive (k nearest filled cells), ``select`` (pose composition, epsilon and
its gradient, constraint, prioritisation, argmax) and ``take``) and the host read of the
fallback flag. ``--split`` also times the three parts as separate dispatches, as the loop
did before they were fused; ``--floor`` times a jitted call that takes the same arguments and
returns one flag read on the host (dispatch and round trip, no work). The archive is a
50 x 50 grid with ``--filled`` of its cells holding random elites; candidates are random
predictions around the robot. Median of the timed steps, after a warm-up that compiles everything.

    python benchmarks/selection.py --out benchmarks/results/selection_cpu.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp

from harness import write_results

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from rfqd_jax import qd  # noqa: E402
from rfqd_jax.algorithms.candidates import CandidateBuffer, choose, take  # noqa: E402
from rfqd_jax.arenas import Arena, build_arena  # noqa: E402
from rfqd_jax.config import ArenaConfig, RepertoireConfig, SelectionConfig  # noqa: E402
from rfqd_jax.selection.policy import CandidateView, SelectionParams, select  # noqa: E402


def random_archive(key: jax.Array, filled: float) -> qd.Repertoire:
    """A 50 x 50 grid with about ``filled`` of its cells holding random elites."""
    rep = qd.repertoire_from_spec(qd.RepertoireSpec(), 36)
    n = int(filled * rep.fitnesses.shape[0])
    k1, k2, k3 = jax.random.split(key, 3)
    rep, _ = qd.add(
        rep,
        jax.random.uniform(k1, (n, 36)),
        jax.random.uniform(k2, (n, 2), minval=-1.5, maxval=1.5),
        -jax.random.uniform(k3, (n,), maxval=jnp.pi),
    )
    return rep


def _buffer(key: jax.Array, capacity: int) -> CandidateBuffer:
    """C random candidates: end poses within 1 m of the start, descriptors in the box."""
    ks = jax.random.split(key, 4)
    local_end_pose = jax.random.uniform(ks[3], (capacity, 3), minval=-1.0, maxval=1.0)
    return CandidateBuffer(
        params=jax.random.uniform(ks[0], (capacity, 36)),
        descriptor=jax.random.uniform(ks[1], (capacity, 2), minval=-1.5, maxval=1.5),
        fitness=jnp.zeros((capacity,)),
        disagreement=jax.random.uniform(ks[2], (capacity,)),
        local_end_pose=local_end_pose,
        mask=jnp.ones((capacity,), bool),
        member_local_end_pose=local_end_pose[:, None],
        member_position_var=jnp.zeros((capacity, 1)),
    )


@jax.jit
def _round_trip(pose: jax.Array, buf: CandidateBuffer, real: qd.Repertoire, arena: Arena, params: SelectionParams) -> jax.Array:
    """The flag () of slot 0: a dispatch with selection's arguments and nothing else to do."""
    return buf.mask[0]


def time_selection(capacity: int, steps: int, filled: float, constraint: str, k: int, dispatch: str) -> dict:
    """Median and 90th-percentile milliseconds of one selection step at buffer capacity C."""
    key = jax.random.PRNGKey(0)
    real = random_archive(key, filled)
    arena_cfg = ArenaConfig()
    arena = build_arena(arena_cfg, 0)
    params = SelectionParams.from_config(
        SelectionConfig(constraint=constraint, novelty_weight=1.0), arena_cfg.beta
    )
    pose = jnp.asarray([0.3, -0.2, 0.5], jnp.float32)
    times = []
    buf = _buffer(jax.random.fold_in(key, capacity), capacity)
    for i in range(steps + 5):
        if not bool(jnp.any(buf.mask)):
            buf = _buffer(jax.random.fold_in(key, i), capacity)
        t0 = time.perf_counter()
        if dispatch == "floor":
            bool(_round_trip(pose, buf, real, arena, params))
            genotype = buf.params
        elif dispatch == "split":
            view = CandidateView(
                local_end_pose=buf.local_end_pose,
                disagreement=buf.disagreement,
                novelty=qd.novelty(real, buf.descriptor, k),
                mask=buf.mask,
                member_local_end_pose=buf.member_local_end_pose,
                member_position_var=buf.member_position_var,
            )
            chosen = select(pose, view, arena, params)
            bool(chosen.fallback)
            buf, genotype, _ = take(buf, chosen.index)
        else:
            chosen, buf, genotype, _ = choose(pose, buf, real, arena, params, k)
            bool(chosen.fallback)
        genotype.block_until_ready()
        if i >= 5:
            times.append(time.perf_counter() - t0)
    times.sort()
    return {
        "capacity": capacity,
        "constraint": constraint,
        "dispatch": dispatch,
        "filled_cells": int(qd.num_filled(real)),
        "median_ms": 1e3 * statistics.median(times),
        "p90_ms": 1e3 * times[int(0.9 * (len(times) - 1))],
        "steps": steps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--capacities", type=int, nargs="+", default=[64, 512, 4096])
    parser.add_argument("--constraints", nargs="+", default=["gradient_contextual", "minimal"])
    parser.add_argument("--steps", type=int, default=200, help="timed selection steps per row")
    parser.add_argument("--filled", type=float, default=0.5, help="fraction of archive cells filled")
    parser.add_argument("--novelty-k", type=int, default=RepertoireConfig().novelty_k)
    parser.add_argument("--split", action="store_true", help="also time novelty, select and take as 3 dispatches")
    parser.add_argument("--floor", action="store_true", help="also time a do-nothing dispatch with the same arguments")
    parser.add_argument("--out", default=None, help="JSON output path")
    args = parser.parse_args()
    rows = [
        time_selection(c, args.steps, args.filled, con, args.novelty_k, dispatch)
        for dispatch in ["fused"] + ["split"] * args.split + ["floor"] * args.floor
        for con in args.constraints
        for c in args.capacities
    ]
    print(f"device: {jax.devices()[0]}")
    print("| candidates C | constraint | dispatch | filled cells | median ms / step | p90 ms |")
    print("| ---: | :--- | :--- | ---: | ---: | ---: |")
    for r in rows:
        print(
            f"| {r['capacity']:,} | {r['constraint']} | {r['dispatch']} | {r['filled_cells']:,} "
            f"| {r['median_ms']:.3f} | {r['p90_ms']:.3f} |"
        )
    if args.out:
        write_results(args.out, rows, novelty_k=args.novelty_k)


if __name__ == "__main__":
    main()
