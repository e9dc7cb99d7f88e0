"""Atomic, verified checkpoints of a whole run with orbax's CheckpointManager.

A checkpoint at evaluation ``n`` holds the runner's run state
(:class:`~rfqd_jax.algorithms.run_state.RunState` with its leading seed axis: archive,
candidate buffer, model and optimiser, counters, the filled slots of the replay buffer (the
rest are empty by construction and restored as such); the RNG keys as ``key_data``), the
worlds' simulator state, and a JSON side (the resolved config, the seeds, a SHA-256 of every
array and one of the JSON side). What may differ between the checkpoint and the resuming
config is :mod:`rfqd_jax.resume_rules`'. Orbax writes to a temporary directory and renames it when complete, so a run
killed mid-save leaves only complete checkpoints; then the SHA-256 of every array file is
written beside them (a checkpoint killed before they were written is verified by its array
digest on restore, and they are written then). On restore the file digests are checked before
orbax reads a file, then both digests are recomputed; a damaged checkpoint is reported and
skipped for the previous one, and once an intact one is restored the damaged ones are moved
aside (``checkpoints/40.damaged``, kept for inspection) so the resumed run can save its
checkpoint 40 again.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from rfqd_jax.algorithms.run_state import RunState
from rfqd_jax.atomic import os_error_in, write_atomic
from rfqd_jax.config import config_to_dict
from rfqd_jax.model.replay_buffer import ReplayBuffer, init_buffer
from rfqd_jax.orbax_errors import orbax_errors_unlogged, tensorstore_os_error
from rfqd_jax.resume_rules import CheckpointError, check_belongs, check_shapes

if TYPE_CHECKING:
    from rfqd_jax.algorithms.runner import Runner


class NoIntactCheckpoint(CheckpointError):
    """The run directory holds checkpoints (or none), and not one of them is intact."""


class CheckpointWriteError(OSError):
    """A checkpoint could not be written (disk full, no permission, ...): those before it are intact.

    ``errno``, ``strerror`` and ``filename`` are those of the failed write (``filename`` the
    checkpoint's directory where the file system error names no file).
    """


_RING_FIELDS = ("inputs", "targets", "valid", "insertion_index")
"""The replay buffer's per-slot arrays: only their filled rows are saved."""


def filled_rows(buffer: ReplayBuffer) -> int:
    """Slots ``[0, rows)`` hold every transition of ``buffer`` (any seed's, if it has a seed axis).

    A ring buffer fills from slot 0, so the rest are still as :func:`init_buffer` made them.
    At least one row: orbax refuses arrays of size zero.
    """
    capacity = buffer.valid.shape[-1]
    return int(min(max(int(np.max(np.asarray(buffer.count))), 1), capacity))


def _to_saveable(state: RunState, world_state: dict[str, Any], rows: int) -> dict[str, Any]:
    """Host arrays to save: the replay buffers cut to their first ``rows`` slots (the capacity axis, behind the seed axis)."""
    cut = {f: getattr(state.buffer, f)[:, :rows] for f in _RING_FIELDS}
    leaves = state.replace(key=jax.random.key_data(state.key), buffer=state.buffer.replace(**cut))
    return {"state": jax.tree_util.tree_map(np.asarray, leaves), "world": jax.tree_util.tree_map(np.asarray, world_state)}


def _refill(saved: ReplayBuffer, like: ReplayBuffer, model_step: int) -> ReplayBuffer:
    """``saved`` (rows cut) back at the capacity of ``like``, the cut-off slots empty."""
    empty = init_buffer(like.valid.shape[-1], model_step)
    full = {}
    for f in _RING_FIELDS:
        part, blank = np.asarray(getattr(saved, f)), np.asarray(getattr(empty, f))
        axis = part.ndim - blank.ndim
        whole = np.array(np.broadcast_to(blank, np.shape(getattr(like, f))))
        whole[(slice(None),) * axis + (slice(0, part.shape[axis]),)] = part
        full[f] = whole
    return saved.replace(**full)


def _digest(tree: Any) -> str:
    sha = hashlib.sha256()
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        leaf = np.ascontiguousarray(np.asarray(leaf))
        sha.update(jax.tree_util.keystr(path).encode())
        sha.update(str(leaf.dtype).encode() + str(leaf.shape).encode())
        sha.update(memoryview(leaf).cast("B") if leaf.size else b"")  # no copy of the (large) replay buffer
    return sha.hexdigest()


@dataclass
class Restored:
    """What :meth:`RunCheckpoints.restore` found: the evaluation and the damaged steps skipped."""

    evaluation: int
    skipped: list[int]


def _python_state(runner: Runner) -> dict[str, Any]:
    """The JSON side: the config and the seeds (the counters are arrays of the run state)."""
    return {"config": config_to_dict(runner.config), "seeds": runner.seeds}


def _json_digest(state: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(state, sort_keys=True).encode()).hexdigest()


_FILE_DIGESTS = "state_files.sha256.json"
"""Written into a step's directory once orbax has committed it: the SHA-256 of every array file."""


def _file_digests(step_dir: Path) -> dict[str, str]:
    """SHA-256 of every file under ``step_dir/state`` (relative path to hex digest)."""
    files = sorted(p for p in (step_dir / "state").rglob("*") if p.is_file())
    return {str(p.relative_to(step_dir)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def has_checkpoint(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a checkpoint that :meth:`RunCheckpoints.steps` lists (a run to resume).

    Orbax commits a checkpoint by renaming its temporary directory to the step number; this
    looks for such a directory without opening a manager (which would create ``checkpoints/``).
    """
    return bool(committed_steps(run_dir))


def committed_steps(run_dir: Path) -> list[int]:
    """The evaluations of the committed checkpoints in ``run_dir``, oldest first (no manager opened)."""
    root = Path(run_dir) / "checkpoints"
    return sorted(int(p.name) for p in root.iterdir() if p.is_dir() and p.name.isdigit()) if root.is_dir() else []


class _Damaged(Exception):
    """A checkpoint that cannot be trusted (the reason is the message)."""


class RunCheckpoints:
    """Keep-last-N checkpoints of one run directory (all the runner's seeds in each)."""

    def __init__(self, run_dir: Path, keep: int) -> None:
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
        self._root = Path(run_dir).absolute() / "checkpoints"
        self._manager = ocp.CheckpointManager(self._root, options=options)

    def steps(self) -> list[int]:
        """Evaluations at which complete checkpoints exist, oldest first."""
        return sorted(self._manager.all_steps())

    def save(self, runner: Runner) -> None:
        """Checkpoint ``runner`` at its current evaluation (blocking until written).

        Raises:
            CheckpointWriteError: a file system error (disk full, permission denied, ...);
                the checkpoints committed before are untouched.
        """
        try:
            with orbax_errors_unlogged():
                self._save(runner)
        except Exception as err:
            failed = os_error_in(err) or tensorstore_os_error(err)
            if failed is None:
                raise
            where = failed.filename or str(self._root / str(runner.evaluation))
            raise CheckpointWriteError(failed.errno, failed.strerror or str(failed), where) from err

    def _save(self, runner: Runner) -> None:
        rows = filled_rows(runner.state.buffer)
        tree = _to_saveable(runner.state, runner.world.get_state(), rows)
        python = {**_python_state(runner), "buffer_rows": rows}
        meta = {**python, "digest": _digest(tree), "python_digest": _json_digest(python)}
        args = ocp.args.Composite(state=ocp.args.StandardSave(tree), meta=ocp.args.JsonSave(meta))
        step = runner.evaluation
        self._manager.save(step, args=args, force=True)
        self._manager.wait_until_finished()
        self._write_file_digests(step)

    def _write_file_digests(self, step: int) -> None:
        """The SHA-256 of every array file of committed checkpoint ``step``, beside them."""
        step_dir = self._root / str(step)
        write_atomic(step_dir / _FILE_DIGESTS, json.dumps(_file_digests(step_dir)))

    def _set_aside(self, step: int) -> Path:
        """Move damaged checkpoint ``step`` to ``checkpoints/<step>.damaged`` (``.damaged.1``, ...
        if taken), out of the manager's steps: a resumed run saves that step again."""
        target = self._root / f"{step}.damaged"
        n = 0
        while target.exists():
            n += 1
            target = self._root / f"{step}.damaged.{n}"
        (self._root / str(step)).rename(target)
        self._manager.reload()
        return target

    def restore(self, runner: Runner, allow_config_change: bool = False) -> Restored:
        """Load the newest intact checkpoint into ``runner``.

        Raises:
            CheckpointError: no checkpoint, every checkpoint damaged, a checkpoint of other
                seeds or of an earlier version's run state, or the checkpoint's config differs
                from ``runner.config`` (unless ``allow_config_change``; the
                :data:`~rfqd_jax.resume_rules.BOOKKEEPING` keys of ``loop`` may differ), or the
                checkpoint is past ``runner.config.loop.budget``.
        """
        skipped: list[int] = []
        for step in reversed(self.steps()):
            try:
                python, tree = self._load(step, runner, allow_config_change)
            except _Damaged as err:
                print(f"checkpoint {step} is damaged ({err}); trying the previous one")
                skipped.append(step)
                continue
            if step > runner.config.loop.budget:
                raise CheckpointError(
                    f"the run has made {step} evaluations, more than loop.budget={runner.config.loop.budget}: "
                    "a budget can be raised on resume, not lowered"
                )
            state = tree["state"]
            buffer = _refill(state.buffer, runner.state.buffer, runner.config.model.model_step)
            state = jax.tree_util.tree_map(jax.numpy.asarray, state.replace(buffer=buffer)).replace(
                key=jax.random.wrap_key_data(jax.numpy.asarray(state.key))
            )
            for damaged in skipped:
                print(f"damaged checkpoint {damaged} moved to {self._set_aside(damaged)} (kept for inspection)")
            runner.world.set_state(tree["world"])
            runner.restored(state)
            return Restored(evaluation=step, skipped=skipped)
        raise NoIntactCheckpoint("no intact checkpoint to resume from" + (f" (damaged: {skipped})" if skipped else ""))

    def _load(self, step: int, runner: Runner, allow_config_change: bool) -> tuple[dict[str, Any], dict[str, Any]]:
        """The verified JSON side and arrays of checkpoint ``step`` (the replay buffer as saved, cut).

        Raises:
            _Damaged: unreadable, or a digest that does not match.
            CheckpointError: intact, but not a checkpoint of ``runner``'s seeds and config.
        """
        try:
            meta = self._manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
            python = {key: meta[key] for key in ("config", "counters", "seeds", "buffer_rows") if key in meta}
        except Exception as err:  # orbax/tensorstore raise many kinds on damaged files
            raise _Damaged(type(err).__name__) from err
        # Checkpoints written before python_digest existed carry only the array digest.
        if meta.get("python_digest", _json_digest(python)) != _json_digest(python):
            raise _Damaged("digest mismatch")
        if "counters" in python:  # counters kept in the JSON side: the run state before they were arrays
            raise CheckpointError(
                f"checkpoint {step} was written by rfqd_jax 0.1, whose checkpoints keep the counters apart "
                "from the run state: resume it with that version (pip install 'rfqd_jax<0.2'), or start the run again"
            )
        changed = check_belongs(python, runner, allow_config_change)
        # Damaged array files are caught here, before orbax reads them: a failed orbax read
        # leaves tensorstore callbacks that print tracebacks at exit. (A checkpoint killed
        # before its file digests were written relies on the array digest below.)
        listed = self._root / str(step) / _FILE_DIGESTS
        if listed.exists():
            try:
                expected = json.loads(listed.read_text())
            except ValueError as err:
                raise _Damaged("file digests unreadable") from err
            if _file_digests(self._root / str(step)) != expected:
                raise _Damaged("file digest mismatch")
        rows = python.get("buffer_rows", runner.state.buffer.valid.shape[-1])
        template = _to_saveable(runner.state, runner.world.get_state(), rows)
        try:
            tree = self._manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(template)))["state"]
        except Exception as err:
            if listed.exists():  # every file as written: the arrays are not this version's state
                raise CheckpointError(
                    f"checkpoint {step} is intact but holds another version's run state ({type(err).__name__}): "
                    "it was written by an older or newer rfqd_jax; resume it with that version"
                ) from err
            raise _Damaged(type(err).__name__) from err
        if _digest(tree) != meta.get("digest"):
            raise _Damaged("digest mismatch")
        check_shapes(step, tree, template, python, runner, changed)
        if not listed.exists():  # killed between orbax's commit and the digests: intact, now listed
            self._write_file_digests(step)
        return python, tree
