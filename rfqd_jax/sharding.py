"""Device meshes and placement: one 1-D mesh, pytrees sharded on their leading axis or replicated.

The work of this package splits along one axis with no communication: the seeds of a
runner (:class:`~rfqd_jax.algorithms.runner.Runner`) and the candidate batch of an imagined
generation. So a mesh is 1-D (axis :data:`AXIS`) over this
process's devices; arrays that carry that axis get ``PartitionSpec(AXIS)`` on their leading
dimension, everything else (model weights shared by the batch, the MJX model) is replicated.
``jax.jit`` then partitions the vmapped steps itself (GSPMD), with no change to the numeric
code; the model trainer's default seed mapping (``model.seed_mapping: map``) loops over each
device's own seeds under ``jax.shard_map`` (:func:`rfqd_jax.seed_axis.map_seeds`).

Multi-host: :func:`initialize_distributed` joins a ``jax.distributed`` job; each process
keeps a mesh over its own (addressable) devices and runs its share of the seeds
(:func:`process_seeds`), since replications never talk to each other.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, TypeVar

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from rfqd_jax.config import ConfigError, ParallelConfig

AXIS = "batch"
"""Name of the mesh's only axis: seeds, or candidates of one imagined generation."""

Tree = TypeVar("Tree")


def make_mesh(num_devices: int = 0, devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D mesh over the first ``num_devices`` of ``devices`` (default: this process's); 0 takes all.

    Raises:
        ConfigError: more devices asked for than there are (names ``parallel.devices``).
    """
    available = list(devices) if devices is not None else jax.local_devices()
    num = num_devices or len(available)
    if num > len(available):
        raise ConfigError(
            f"parallel.devices: {num} requested but this process has {len(available)} "
            f"({available[0].platform}); allowed: 0 (all) or 1 to {len(available)}"
        )
    return Mesh(np.array(available[:num]), (AXIS,))


def mesh_from_config(parallel: ParallelConfig) -> Mesh | None:
    """The mesh of ``parallel.devices``, or None for one device (nothing is placed)."""
    if parallel.devices == 1 or (parallel.devices == 0 and jax.local_device_count() == 1):
        return None
    return make_mesh(parallel.devices)


def leading_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over the mesh, other axes whole."""
    return NamedSharding(mesh, PartitionSpec(AXIS))


def replicated_sharding(mesh: Mesh) -> NamedSharding:
    """A full copy on every device of the mesh."""
    return NamedSharding(mesh, PartitionSpec())


def shard_leading(tree: Tree, mesh: Mesh) -> Tree:
    """Every leaf (leading axis N, N a multiple of the mesh size) split on that axis over the mesh.

    Leaves with no elements (MJX data has several, e.g. (S, 0, 3)) are replicated: XLA returns
    them replicated whatever their input placement, and a jitted function fed its own output
    would otherwise compile a second time for the changed placement.
    """
    split, whole = leading_sharding(mesh), replicated_sharding(mesh)
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, whole if np.size(x) == 0 else split), tree)


def first_device() -> jax.sharding.SingleDeviceSharding:
    """This process's first device, where one run (or one MJX world) keeps its committed arrays."""
    return jax.sharding.SingleDeviceSharding(jax.local_devices()[0])


def replicate(tree: Tree, mesh: Mesh) -> Tree:
    """Every leaf copied to every device of the mesh."""
    return jax.device_put(tree, replicated_sharding(mesh))


def shard_by_axes(tree: Tree, axes: Any, mesh: Mesh) -> Tree:
    """Leaves whose ``vmap`` in-axis (``axes``, a matching tree of 0 / None) is 0 split, the rest replicated."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    leaf_axes = treedef.flatten_up_to(axes)
    placed = [shard_leading(x, mesh) if a == 0 else replicate(x, mesh) for x, a in zip(leaves, leaf_axes)]
    return jax.tree_util.tree_unflatten(treedef, placed)


def check_divisible(size: int, mesh: Mesh, what: str) -> None:
    """Refuse a leading axis of ``size`` that the mesh cannot split evenly.

    Raises:
        ConfigError: naming ``parallel.devices`` and the device counts that would do.
    """
    num = mesh.devices.size
    if size % num:
        allowed = [d for d in range(1, size + 1) if size % d == 0 and d <= jax.local_device_count()]
        raise ConfigError(
            f"parallel.devices: {num} devices cannot split {size} {what} evenly; "
            f"allowed: {', '.join(map(str, allowed))}"
        )


def initialize_distributed(parallel: ParallelConfig) -> bool:
    """Join the ``jax.distributed`` job when ``parallel.distributed``; returns whether it is initialised.

    Must run before any other JAX computation of the process. The coordinator comes from
    ``JAX_COORDINATOR_ADDRESS`` (host:port of process 0), ``JAX_NUM_PROCESSES`` and
    ``JAX_PROCESS_ID``; unset ones are left to JAX's cluster auto-detection (SLURM, Open MPI, ...).
    A second call is a no-op.
    """
    if not parallel.distributed:
        return False
    if not jax.distributed.is_initialized():
        env = os.environ
        jax.distributed.initialize(
            coordinator_address=env.get("JAX_COORDINATOR_ADDRESS"),
            num_processes=int(env["JAX_NUM_PROCESSES"]) if "JAX_NUM_PROCESSES" in env else None,
            process_id=int(env["JAX_PROCESS_ID"]) if "JAX_PROCESS_ID" in env else None,
        )
    return True


def process_seeds(seeds: Sequence[int]) -> list[int]:
    """This process's share of ``seeds``: a contiguous block, all of them in a one-process job.

    Raises:
        ConfigError: the seeds do not split evenly over the processes.
    """
    count, index = jax.process_count(), jax.process_index()
    if len(seeds) % count:
        raise ConfigError(f"parallel.distributed: {len(seeds)} seeds cannot split evenly over {count} processes")
    share = len(seeds) // count
    return list(seeds[index * share : (index + 1) * share])
