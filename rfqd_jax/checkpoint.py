"""Atomic, verified checkpoints of a whole run with orbax's CheckpointManager.

A checkpoint at evaluation ``n`` holds the device state (:class:`LoopArrays`: archive,
candidate buffer, model and optimiser, replay buffer; the RNG key as ``key_data``), the
world's simulator state, and a JSON of the Python side (counters, the resolved config, a
SHA-256 of every array). Orbax writes to a temporary directory and renames it when complete,
so a run killed mid-save leaves only complete checkpoints; on restore the digest is
recomputed and a damaged checkpoint is reported and skipped for the previous one.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from rfqd_jax.algorithms.counters import Counters
from rfqd_jax.algorithms.loop import LoopArrays, Runner
from rfqd_jax.config import config_to_dict


class CheckpointError(RuntimeError):
    """No usable checkpoint, or one that does not belong to this config."""


def _to_saveable(arrays: LoopArrays, world_state: dict[str, Any]) -> dict[str, Any]:
    leaves = arrays.replace(key=jax.random.key_data(arrays.key))
    return {"arrays": jax.tree_util.tree_map(np.asarray, leaves), "world": jax.tree_util.tree_map(np.asarray, world_state)}


def _digest(tree: Any) -> str:
    sha = hashlib.sha256()
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        leaf = np.ascontiguousarray(np.asarray(leaf))
        sha.update(jax.tree_util.keystr(path).encode())
        sha.update(str(leaf.dtype).encode() + str(leaf.shape).encode())
        sha.update(leaf.tobytes())
    return sha.hexdigest()


@dataclass
class Restored:
    """What :meth:`RunCheckpoints.restore` found: the evaluation and the damaged steps skipped."""

    evaluation: int
    skipped: list[int]


class RunCheckpoints:
    """Keep-last-N checkpoints of one run directory."""

    def __init__(self, run_dir: Path, keep: int) -> None:
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
        self._manager = ocp.CheckpointManager(Path(run_dir).absolute() / "checkpoints", options=options)

    def steps(self) -> list[int]:
        """Evaluations at which complete checkpoints exist, oldest first."""
        return sorted(self._manager.all_steps())

    def save(self, runner: Runner) -> None:
        """Checkpoint ``runner`` at its current evaluation (blocking until written)."""
        tree = _to_saveable(runner.arrays, runner.world.get_state())
        meta = {
            "counters": runner.counters.as_dict(),
            "config": config_to_dict(runner.config),
            "digest": _digest(tree),
        }
        step = runner.counters.evaluations
        self._manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(tree), meta=ocp.args.JsonSave(meta)), force=True)
        self._manager.wait_until_finished()

    def restore(self, runner: Runner, allow_config_change: bool = False) -> Restored:
        """Load the newest intact checkpoint into ``runner``.

        Raises:
            CheckpointError: no checkpoint, every checkpoint damaged, or the checkpoint's config
                differs from ``runner.config`` (unless ``allow_config_change``).
        """
        template = _to_saveable(runner.arrays, runner.world.get_state())
        skipped: list[int] = []
        for step in reversed(self.steps()):
            try:
                loaded = self._manager.restore(
                    step, args=ocp.args.Composite(state=ocp.args.StandardRestore(template), meta=ocp.args.JsonRestore())
                )
            except Exception as err:  # orbax/tensorstore raise many kinds on damaged files
                print(f"checkpoint {step} is damaged ({type(err).__name__}); trying the previous one")
                skipped.append(step)
                continue
            meta, tree = loaded["meta"], loaded["state"]
            if _digest(tree) != meta.get("digest"):
                print(f"checkpoint {step} is damaged (digest mismatch); trying the previous one")
                skipped.append(step)
                continue
            saved_config = _what_it_computes(meta["config"])
            current = _what_it_computes(json.loads(json.dumps(config_to_dict(runner.config))))
            if saved_config != current and not allow_config_change:
                changed = sorted(_diff(saved_config, current))
                raise CheckpointError(
                    f"the run was started with a different config (changed: {', '.join(changed)}); "
                    "pass --allow-config-change to resume anyway"
                )
            arrays = tree["arrays"]
            runner.arrays = jax.tree_util.tree_map(jax.numpy.asarray, arrays).replace(
                key=jax.random.wrap_key_data(jax.numpy.asarray(arrays.key))
            )
            runner.world.set_state(tree["world"])
            runner.counters = Counters(**meta["counters"])
            return Restored(evaluation=step, skipped=skipped)
        raise CheckpointError("no intact checkpoint to resume from" + (f" (damaged: {skipped})" if skipped else ""))


def _what_it_computes(config: dict[str, Any]) -> dict[str, Any]:
    """A config mapping without ``parallel``: a run may resume on other devices."""
    return {k: v for k, v in config.items() if k != "parallel"}


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for key in sorted(set(a) | set(b)):
            out += _diff(a.get(key), b.get(key), f"{prefix}.{key}" if prefix else key)
        return out
    return [] if a == b else [prefix]
