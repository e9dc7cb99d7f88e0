"""Pytree helpers over a leading seed axis (the S runs of a runner, the model trainer).

:func:`map_seeds` runs one seed's function over the axis in one of two ways (the config key
``model.seed_mapping`` picks the trainer's):

* ``"map"``: ``jax.lax.map``, a loop whose body is the unbatched computation, so seed s's
  result is bit for bit the one it gets alone, whatever S and the other seeds' data
  (measured for the model trainer on the CPU, ``tests/model/test_training.py``). The seeds
  run one after the other: on an accelerator a small model leaves the device mostly idle.
* ``"vmap"``: ``jax.vmap``, one batched computation: all seeds' work in each kernel, for
  throughput on an accelerator. XLA rounds batched matmuls and reductions differently
  depending on S, so a seed's result may differ from its result alone in the last bits.

On a device mesh (the seeds split over the mesh's axis), ``"map"`` runs under
``jax.shard_map``: each device loops over its own seeds, so the devices work in parallel and
every seed runs the unbatched computation, though XLA compiles that partitioned loop apart
from the single-device one: measured on 4 CPU devices (jax 0.10.2), the trained weights lie
up to 4.8e-7 from those on one device. ``"vmap"`` is partitioned by ``jax.jit``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, PartitionSpec

from rfqd_jax.sharding import AXIS
from rfqd_jax.types import Array

Tree = TypeVar("Tree")

@jax.jit
def stack_trees(trees: list[Tree]) -> Tree:
    """Stack equally shaped pytrees on a new leading (seed) axis (one dispatch, not one per leaf)."""
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *trees)


def tree_where(cond: Array, new: Tree, old: Tree) -> Tree:
    """``new`` if ``cond`` () else ``old``, leaf by leaf."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(cond, a, b), new, old)


where_seeds = jax.jit(jax.vmap(tree_where))
"""Per seed, ``new`` where ``mask`` (S,) else ``old``: ``where_seeds(mask, new, old)`` on trees of leading axis S."""


@jax.jit
def take_seed(tree: Tree, index: int | Array) -> Tree:
    """Seed ``index``'s slice of a pytree of leading axis S (static fields kept; one program for every index)."""
    return jax.tree_util.tree_map(lambda leaf: leaf[index], tree)


def map_seeds(fn: Callable[..., Any], args: tuple[Any, ...], mapping: str = "map", mesh: Mesh | None = None) -> Any:
    """``fn`` applied to each seed's slice of ``args`` (pytrees of leading axis S), results stacked.

    For use inside ``jax.jit``. ``mapping`` is ``"map"`` or ``"vmap"`` (module docstring); ``mesh``, when
    given, is the 1-D mesh the seed axis is split over (S divisible by its size).

    Raises:
        ValueError: an unknown ``mapping``.
    """
    if mapping == "vmap":
        return jax.vmap(fn)(*args)
    if mapping != "map":
        raise ValueError(f"seed mapping {mapping!r}: allowed map, vmap")

    def loop(*local: Any) -> Any:
        return jax.lax.map(lambda seed_args: fn(*seed_args), local)

    if mesh is None:
        return loop(*args)
    # no collective inside: each device's loop is independent, so the varying-axes check is off
    # (the loops in one seed's body start from constants, which it would ask to cast by hand)
    spec = PartitionSpec(AXIS)
    return jax.shard_map(loop, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)(*args)
