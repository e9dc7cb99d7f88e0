"""What may differ between a checkpoint and the config that resumes it.

A resume continues the run exactly, so by default the config must be the checkpoint's own:
only the :data:`BOOKKEEPING` keys of ``loop`` (when to stop, log and save, and where) and
``parallel`` (the devices) may change. ``--allow-config-change`` lets any other key change,
except one that sizes the run state (:func:`check_shapes`).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from rfqd_jax.config import Config, ConfigError, config_from_dict, config_to_dict

if TYPE_CHECKING:
    from rfqd_jax.algorithms.runner import Runner


class CheckpointError(RuntimeError):
    """No usable checkpoint, or one that does not belong to this config."""


def check_belongs(python: dict[str, Any], runner: Runner, allow_config_change: bool) -> list[str]:
    """Raise :class:`CheckpointError` if the checkpoint is of other seeds or another config;
    return the config keys that changed (empty, or allowed by ``allow_config_change``)."""
    if python.get("seeds") != runner.seeds:
        raise CheckpointError(f"the checkpoint holds seeds {python.get('seeds')}, not {runner.seeds}")
    changed = _config_changes(python, runner)
    if changed and not allow_config_change:
        raise CheckpointError(
            f"the run was started with a different config (changed: {', '.join(changed)}); "
            "pass --allow-config-change to resume anyway"
        )
    return changed


def _config_changes(python: dict[str, Any], runner: Runner) -> list[str]:
    """The dotted keys, sorted, whose checkpointed value differs from ``runner.config`` (bookkeeping and ``parallel`` aside)."""
    return sorted(_diff(_what_it_computes(_with_defaults(python["config"])), _what_it_computes(_as_saved(runner.config))))


def check_shapes(
    step: int, tree: dict[str, Any], template: dict[str, Any], python: dict[str, Any], runner: Runner, changed: list[str]
) -> None:
    """Raise :class:`CheckpointError` if checkpoint ``step`` cannot continue in ``runner``'s arrays.

    Orbax restores the shapes it saved whatever the template, so a resume with
    ``--allow-config-change`` and a key that sizes the run state (``model.hidden_sizes``,
    ``imagination.batch_size``, ...) would go on with the old arrays under the new config.
    ``model.replay_capacity`` may change while the ring has not wrapped and its transitions
    fit the new capacity: their slots are then the same in both. ``changed``: the config keys
    that differ from the checkpoint's (:func:`check_belongs`), named in the message.
    """
    because = f" (config changed: {', '.join(changed)})" if changed else ""
    saved_leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    for (path, saved), wanted in zip(saved_leaves, jax.tree_util.tree_leaves(template), strict=True):
        if np.shape(saved) != np.shape(wanted):
            raise CheckpointError(
                f"checkpoint {step} holds {jax.tree_util.keystr(path)} of shape {np.shape(saved)}, this config's run "
                f"state {np.shape(wanted)}{because}: a key that sizes the run state cannot change on resume"
            )
    count = int(np.max(np.asarray(tree["state"].buffer.count)))
    before = python["config"].get("model", {}).get("replay_capacity", runner.config.model.replay_capacity)
    now = runner.config.model.replay_capacity
    if now != before and count > min(before, now):
        raise CheckpointError(
            f"checkpoint {step} holds {count} transitions in a ring of {before}: model.replay_capacity "
            f"cannot become {now} (it may change only while the ring holds fewer transitions than either capacity)"
        )


BOOKKEEPING = ("budget", "log_every", "checkpoint_every", "keep_checkpoints", "run_dir")
"""``loop`` keys that decide when a run stops, logs and saves, and where, never what it computes:
a resume may change them (``loop.budget=20000`` extends a finished run exactly as a run begun
with that budget would have gone on)."""


BEHAVIOUR_BEFORE = {("loop", "fall_reset_after"): 0, ("selection", "refill_on_fallback"): False}
"""Keys whose default is not the behaviour before they existed, with the value that is: a run
begun before ``loop.fall_reset_after`` never reset a fallen robot, so resuming it with the
default is a config change (``loop.fall_reset_after=0`` resumes it exactly); likewise a run begun
before ``selection.refill_on_fallback`` took the fallback at once."""


def _with_defaults(saved: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint's config with the keys added since it was written at the behaviour before them.

    Mostly a new key's default is that behaviour (e.g. ``selection.risk``), so a
    run begun before the key existed resumes; :data:`BEHAVIOUR_BEFORE` names the others. A
    saved config that no longer validates (a key since removed) is compared as it is, and the
    difference is reported.
    """
    saved = {section: dict(keys) if isinstance(keys, dict) else keys for section, keys in saved.items()}
    for (section, key), before in BEHAVIOUR_BEFORE.items():
        if isinstance(saved.get(section), dict):
            saved[section].setdefault(key, before)
    try:
        return _as_saved(config_from_dict(saved))
    except ConfigError:
        return saved


def _as_saved(config: Config) -> dict[str, Any]:
    """``config`` as a checkpoint holds it: the JSON round trip of its mapping (lists, not tuples)."""
    return json.loads(json.dumps(config_to_dict(config)))


def _what_it_computes(config: dict[str, Any]) -> dict[str, Any]:
    """A config mapping without ``parallel`` (a run may resume on other devices) and bookkeeping."""
    out = {k: v for k, v in config.items() if k != "parallel"}
    out["loop"] = {k: v for k, v in out.get("loop", {}).items() if k not in BOOKKEEPING}
    return out


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for key in sorted(set(a) | set(b)):
            out += _diff(a.get(key), b.get(key), f"{prefix}.{key}" if prefix else key)
        return out
    return [] if a == b else [prefix]
