"""A custom World and a custom piece of arena, run through the RF-QD loop.

What it shows:

* a signed distance written by the user: a rectangular no-go zone (a rug the robot must not
  walk on), differentiable with ``jax.grad``, composed by ``min`` with the configured arena's
  :func:`rfqd_jax.arenas.signed_distance` the way the arena composes its own boundary and
  columns (positive in the safe region, negative inside the unsafe set);
* a class implementing the :class:`rfqd_jax.world.World` protocol (``pose``, ``execute``,
  ``reset``, ``get_state``, ``set_state``) that wraps the MuJoCo C world, logs every
  behaviour, and reports a behaviour whose torso path entered the zone as ``collided``;
* :class:`rfqd_jax.algorithms.runner.Runner` driving RF-QD on that world (wrapped as the runner's one robot by :class:`rfqd_jax.world.seed_worlds.WorldList`) for a handful of
  evaluations: a flagged behaviour never enters the archive, and the next step is a
  recovery move.

The loop's own safety constraint and recovery policy use the configured arena
(``arena.*``); the World reaches the loop only through what ``execute`` returns.

Run it (well under a minute on a 2-core CPU)::

    python examples/custom_world.py
    python examples/custom_world.py --budget 40 --zone 0.3 0.0 0.1 0.4 loop.random_init=20

Trailing ``KEY=VALUE`` arguments override the run config, as for ``python -m rfqd_jax.train``.
"""

from __future__ import annotations

import argparse
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax import arenas
from rfqd_jax.algorithms.runner import Runner
from rfqd_jax.algorithms.counters import as_dict
from rfqd_jax.config import load_config
from rfqd_jax.state import compose_pose
from rfqd_jax.world import BehaviourResult, World, make_world
from rfqd_jax.world.seed_worlds import WorldList

SMALL = [
    "model.hidden_sizes=[32, 32]", "model.model_step=10", "model.max_epochs=10", "model.replay_capacity=4000",
    "imagination.batch_size=32", "imagination.num_added=8", "imagination.max_generations=4",
    "imagination.candidate_capacity=16", "loop.random_init=8", "loop.retrain_every=6",
]
"""Sizes of the example: a small model and imagination, so that a run of ~15 evaluations takes seconds."""


def box_distance(xy: jax.Array, centre: jax.Array, half_size: jax.Array) -> jax.Array:
    """Signed distance (...,) from points (..., 2) to an axis-aligned box: negative inside it."""
    q = jnp.abs(xy - centre) - half_size
    outside = jnp.maximum(q, 0.0)
    sq = jnp.sum(outside**2, axis=-1)
    # sqrt with a zero gradient at 0 (inside the box, or on its faces) instead of NaN
    norm = jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)
    return norm + jnp.minimum(jnp.max(q, axis=-1), 0.0)


def composed_distance(arena: arenas.Arena, zone: jax.Array, xy: jax.Array) -> jax.Array:
    """Distance (...,) to the arena's unsafe set united with the box ``zone`` = (cx, cy, hx, hy)."""
    return jnp.minimum(arenas.signed_distance(arena, xy), box_distance(xy, zone[:2], zone[2:]))


@jax.jit
def path_distance(arena: arenas.Arena, zone: jax.Array, result: BehaviourResult) -> jax.Array:
    """Smallest composed distance () along the torso path of ``result`` (start-frame poses mapped to the world)."""
    path = compose_pose(result.start_pose, result.trajectory.poses)  # (T + 1, 3) world poses
    return jnp.min(composed_distance(arena, zone, path[:, :2]))


distance_gradient = jax.jit(jax.grad(composed_distance, argnums=2))
"""Gradient (2,) of :func:`composed_distance` at one point (2,): the direction towards safety."""


class ZoneWorld:
    """A World that wraps another, flags behaviours entering a no-go zone, and logs them all."""

    def __init__(self, inner: World, arena: arenas.Arena, zone: tuple[float, float, float, float]) -> None:
        self.inner = inner
        self.arena = arena
        self.zone = jnp.asarray(zone, jnp.float32)
        self.log: list[dict[str, Any]] = []

    @property
    def pose(self) -> jax.Array:
        """The wrapped world's pose (3,)."""
        return self.inner.pose

    def execute(self, params: jax.Array) -> BehaviourResult:
        """Execute in the wrapped world; ``collided`` also when the torso path entered the zone."""
        result = self.inner.execute(params)
        closest = float(path_distance(self.arena, self.zone, result))
        entered = closest <= 0.0
        if entered:
            result = result.replace(collided=jnp.asarray(True))
        end = np.asarray(result.end_pose)
        self.log.append({
            "x": float(end[0]), "y": float(end[1]), "closest": closest, "entered": entered,
            "gradient": np.asarray(distance_gradient(self.arena, self.zone, result.end_pose[:2])).tolist(),
        })
        return result

    def reset(self) -> None:
        """The wrapped world's manual reset."""
        self.inner.reset()

    def get_state(self) -> dict[str, Any]:
        """The wrapped world's state (the log is not part of it)."""
        return self.inner.get_state()

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`."""
        self.inner.set_state(state)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run RF-QD on a :class:`ZoneWorld`; returns the loop's rows, the world's log and the final counters."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--budget", type=int, default=16, help="real evaluations (default 16)")
    parser.add_argument("--zone", type=float, nargs=4, default=(0.25, 0.0, 0.1, 0.6), metavar=("CX", "CY", "HX", "HY"),
                        help="no-go box: centre and half sizes in m (default 0.25 0 0.1 0.6: a strip ahead of the start)")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, e.g. loop.random_init=4")
    args = parser.parse_args(argv)
    config = load_config(None, [*SMALL, *args.overrides, f"loop.budget={args.budget}"])

    arena = arenas.build_arena(config.arena, config.seed)  # the same arena the Runner builds
    zone = jnp.asarray(args.zone, jnp.float32)
    if not float(composed_distance(arena, zone, jnp.zeros(2))) > 0:
        parser.error(f"--zone {args.zone}: the start (0, 0) must lie outside the zone")
    world = ZoneWorld(make_world(config, columns=arenas.columns(arena)), arena, args.zone)
    runner = Runner(config, world=WorldList([world]))  # one seed: config.seed

    rows = []
    print(" eval  mode       end x   end y  closest  entered  status     gradient at end")
    while not runner.done:
        (row,) = runner.step()
        entry = world.log[-1]
        rows.append(row)
        print(f"{row['evaluation']:5d}  {row['mode']:9s} {row['x']:+6.2f}  {row['y']:+6.2f}  {entry['closest']:+7.3f}  "
              f"{str(entry['entered']):7s}  {row['status']:9s}  ({entry['gradient'][0]:+.2f}, {entry['gradient'][1]:+.2f})")
    counters = as_dict(jax.device_get(runner.state.counters), 0)
    print(f"{sum(e['entered'] for e in world.log)} of {len(rows)} behaviours entered the zone; "
          f"archive holds {int(rows[-1]['num_filled'])} gaits, {counters['recovery_steps']} recovery moves")
    return {"rows": rows, "log": world.log, "counters": counters, "arena": arena, "zone": zone}


if __name__ == "__main__":
    main()
