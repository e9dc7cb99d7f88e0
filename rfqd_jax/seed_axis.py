"""Pytree helpers over a leading seed axis (the S runs of a runner)."""

from __future__ import annotations

from typing import TypeVar

import jax
import jax.numpy as jnp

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
