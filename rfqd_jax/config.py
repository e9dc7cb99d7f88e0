"""One typed schema for every setting, loaded from YAML with command-line overrides.

Each section is a frozen dataclass; a field's ``metadata`` may carry ``range=(lo, hi)``
(inclusive) and, via ``typing.Literal``, the allowed choices. :func:`load_config`
turns a nested mapping into the schema and raises :class:`ConfigError` with the dotted
key and what is allowed — the CLI prints that one line and exits non-zero.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import textwrap
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml


class ConfigError(ValueError):
    """An invalid configuration: the message names the key and what is allowed."""


def _rng(lo: float | None, hi: float | None, default: Any) -> Any:
    return field(default=default, metadata={"range": (lo, hi)})


@dataclass(frozen=True)
class WorldConfig:
    """How one behaviour is executed and which simulator runs the sequential loop."""

    backend: Literal["mujoco", "mjx"] = "mujoco"
    settle_s: float = _rng(0.0, 10.0, 0.5)
    gait_s: float = _rng(0.01, 60.0, 3.0)
    ctrl_dt: float = _rng(1e-4, 0.1, 0.01)
    sim_dt: float = _rng(1e-4, 0.1, 0.005)
    solver_iterations: int = _rng(1, 100, 4)
    ls_iterations: int = _rng(1, 100, 6)
    torso_min_height: float = _rng(0.0, 1.0, 0.03)


@dataclass(frozen=True)
class ControllerConfig:
    """The 36-parameter periodic controller (docs/design.md, "The controller")."""

    hip_amplitude: float = _rng(0.0, 1.5708, math.pi / 8)
    pitch_amplitude: float = _rng(0.0, 1.5708, math.pi / 4)
    samples_per_period: int = _rng(2, 10000, 100)
    period_s: float = _rng(0.01, 100.0, 1.0)
    kernel_half_width: int = _rng(0, 1000, 10)
    kernel_sigma: float = _rng(1e-3, 1000.0, 10.0 / 3.0)


@dataclass(frozen=True)
class TaskConfig:
    """Omni-directional task: descriptor bounds are [-bound, bound] per axis."""

    descriptor_bound: float = _rng(0.01, 100.0, 1.5)


@dataclass(frozen=True)
class ArenaConfig:
    """Safe region (circle) or closed room with columns (paper sections 4.2-4.5)."""

    kind: Literal["circle", "room"] = "circle"
    radius: float = _rng(0.1, 100.0, 2.0)
    room_size: float = _rng(0.5, 100.0, 4.0)
    num_columns: int = _rng(0, 100, 0)
    columns: tuple[tuple[float, float], ...] = ()
    column_radius: float = _rng(0.01, 5.0, 0.15)
    column_clearance: float = _rng(0.0, 10.0, 0.4)
    beta: float = _rng(0.0, 10.0, 0.0)
    reset_margin: float = _rng(0.0, 100.0, 0.5)
    wall_height: float = _rng(0.01, 10.0, 0.3)

    def _validate(self, prefix: str) -> None:
        """A room's explicit columns must stand inside its walls."""
        if self.kind != "room":
            return
        half = self.room_size / 2.0
        section = f"{prefix}." if prefix else ""
        for i, (x, y) in enumerate(self.columns):
            if abs(x) > half or abs(y) > half:
                raise ConfigError(
                    f"{section}columns[{i}]: ({x}, {y}) is outside the room; allowed: x and y in "
                    f"[{-half}, {half}] ({section}room_size / 2)"
                )


@dataclass(frozen=True)
class RepertoireConfig:
    """Archive shape: a grid over the descriptor bounds or a CVT of seeded centroids."""

    kind: Literal["grid", "cvt"] = "grid"
    resolution: tuple[int, int] = _rng(1, 100_000, (50, 50))  # the range bounds each cell count
    num_centroids: int = _rng(1, 1_000_000, 2500)
    cvt_samples: int = _rng(1, 10_000_000, 50_000)
    novelty_k: int = _rng(1, 1000, 10)


@dataclass(frozen=True)
class VariationConfig:
    """Iso+LineDD: z = x + N(0, iso_sigma) + N(0, line_sigma) * (y - x), clipped to [0, 1]."""

    iso_sigma: float = _rng(0.0, 10.0, 0.01)
    line_sigma: float = _rng(0.0, 10.0, 0.2)


@dataclass(frozen=True)
class ModelConfig:
    """Probabilistic ensemble dynamics model and its training (docs/design.md, "The dynamics model")."""

    ensemble_size: int = _rng(2, 64, 4)
    hidden_sizes: tuple[int, ...] = _rng(1, 65536, (500, 500))  # the range bounds each layer's width
    model_step: int = _rng(1, 100, 5)
    learning_rate: float = _rng(1e-7, 1.0, 1e-3)
    weight_decay: float = _rng(0.0, 1.0, 1e-5)
    batch_size: int = _rng(1, 100_000, 512)
    holdout_fraction: float = _rng(0.0, 0.9, 0.1)
    patience: int = _rng(1, 1000, 5)
    min_improvement: float = _rng(0.0, 1.0, 0.01)
    max_epochs: int = _rng(1, 100_000, 50)
    steps_per_epoch: int = _rng(1, 100_000, 20)
    replay_capacity: int = _rng(1, 100_000_000, 1_000_000)

    def _validate(self, prefix: str) -> None:
        """At least one hidden layer (the ranges of the widths are checked with the others)."""
        if not self.hidden_sizes:
            raise ConfigError(f"{prefix + '.' if prefix else ''}hidden_sizes: empty; allowed: a list of one or more layer widths, e.g. [500, 500]")


@dataclass(frozen=True)
class ImaginationConfig:
    """QD in imagination: generations until `num_added` solutions were added, or the cap.

    ``emitter`` picks the optimiser (paper section "Effect of objectives in imagination"):
    ``iso_line_dd`` (the default) draws ``batch_size`` Iso+LineDD offspring per generation;
    the ``cma_*`` emitters are CMA-ME emitters (:mod:`rfqd_jax.qd.cma_me_emitter`) that draw
    ``cma_emitters * cma_population`` samples per generation (``batch_size`` unused) and
    maximise the model disagreement, minimise it, or go along a random direction in
    descriptor space. ``cma_emitters`` defaults to 4 so that 4 x 50 matches the 200
    offspring of the Iso+LineDD default; ``cma_sigma0`` must be in (0, 1]. The emitter is built
    by :func:`rfqd_jax.algorithms.qd_params.imagination_emitter`.
    """

    batch_size: int = _rng(1, 1_000_000, 200)
    num_added: int = _rng(1, 1_000_000, 100)
    max_generations: int = _rng(1, 100_000, 40)
    candidate_capacity: int = _rng(1, 1_000_000, 512)
    emitter: Literal["iso_line_dd", "cma_max_disagreement", "cma_min_disagreement", "cma_random_direction"] = (
        "iso_line_dd"
    )
    cma_sigma0: float = _rng(0.0, 1.0, 0.01)
    cma_population: int = _rng(2, 100_000, 50)
    cma_emitters: int = _rng(1, 1024, 4)

    def _validate(self, prefix: str) -> None:
        """Reject the open end of the ``cma_sigma0`` range, which ``range`` metadata cannot express."""
        if self.cma_sigma0 <= 0.0:
            key = f"{prefix}.cma_sigma0" if prefix else "cma_sigma0"
            raise ConfigError(f"{key}: {self.cma_sigma0!r} is out of range; allowed: (0.0, 1.0]")


@dataclass(frozen=True)
class SelectionConfig:
    """Behaviour selection policy: safety constraint, prioritisation weights, fallback."""

    constraint: Literal[
        "none", "minimal", "contextual", "gradient_minimal", "gradient_contextual", "soft"
    ] = "gradient_contextual"
    safety_weight: float = _rng(-100.0, 100.0, 0.0)
    disagreement_weight: float = _rng(-100.0, 100.0, 0.0)
    novelty_weight: float = _rng(-100.0, 100.0, 1.0)
    fallback: Literal["safest", "recovery"] = "safest"
    # when no candidate passes, first refill the buffer by imagination from the current archive
    # and model and select again; ``fallback`` applies only if still none passes (or the step
    # had refilled already)
    refill_on_fallback: bool = False
    # after a recovery behaviour that collided, the next unsafe step takes a random gait instead
    # of the recovery policy's choice: the archive's displacements were measured in the open and
    # do not hold for a robot in contact, and recovery moves are never archived, so a pinned robot
    # would repeat the same failing one (false: paper Algorithm 1's recovery alone)
    escape_contact: bool = True


@dataclass(frozen=True)
class LoopConfig:
    """The sequential reset-free loop and its bookkeeping."""

    algorithm: Literal["rf_qd", "da_qd", "naive_da_qd", "vanilla_qd"] = "rf_qd"
    budget: int = _rng(1, 10_000_000, 10_000)
    random_init: int = _rng(1, 1_000_000, 100)
    retrain_every: int = _rng(1, 1_000_000, 500)
    # without a progress bar (stderr not a terminal, or --no-progress) one line every this many
    # evaluations; 100 gives a 10,000-evaluation run 100 lines
    log_every: int = _rng(1, 1_000_000, 100)
    checkpoint_every: int = _rng(1, 1_000_000, 500)
    keep_checkpoints: int = _rng(1, 1000, 3)
    # a robot that fell (torso below world.torso_min_height or turned over) in this many
    # behaviours in a row is lying down and learns nothing: the emulated human rights it, for
    # every algorithm, counted as a reset and in ``fall_resets`` (0: never; the paper is silent)
    fall_reset_after: int = _rng(0, 1_000_000, 3)
    run_dir: str = "runs/default"


@dataclass(frozen=True)
class ParallelConfig:
    """Devices a run is spread over (:mod:`rfqd_jax.sharding`).

    ``devices``: how many of this process's devices form the 1-D mesh; 1 (the default) keeps
    everything on the default device, 0 takes them all. Batched replications shard their
    seed axis over the mesh (the number of seeds must be a multiple of it); a single run
    shards the candidate batch of its imagined generations. ``distributed``: call
    ``jax.distributed.initialize()`` (multi-host; coordinator from the ``JAX_COORDINATOR_ADDRESS``,
    ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` environment variables or cluster auto-detection);
    each process then runs its share of the seeds on its own devices.
    """

    devices: int = _rng(0, 65536, 1)
    distributed: bool = False


@dataclass(frozen=True)
class Config:
    """All settings of one run."""

    seed: int = _rng(0, 2**31 - 1, 0)
    world: WorldConfig = WorldConfig()
    controller: ControllerConfig = ControllerConfig()
    task: TaskConfig = TaskConfig()
    arena: ArenaConfig = ArenaConfig()
    repertoire: RepertoireConfig = RepertoireConfig()
    variation: VariationConfig = VariationConfig()
    model: ModelConfig = ModelConfig()
    imagination: ImaginationConfig = ImaginationConfig()
    selection: SelectionConfig = SelectionConfig()
    loop: LoopConfig = LoopConfig()
    parallel: ParallelConfig = ParallelConfig()


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert lists to tuples."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping of {_type_name(tp)} settings, got {value!r}")
        return _build(tp, value, key)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{key}: {value!r} is not allowed; allowed values: {', '.join(map(str, allowed))}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin in (typing.Union, types.UnionType):
        raise ConfigError(f"{key}: union types are not supported by the schema")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is int:
        value = _number(value)
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            return int(value)  # 2000.0, 1e3
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer (e.g. 2000, 2000.0 or 2e3), got {value!r}")
        return value
    if tp is float:
        value = _number(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported type {tp!r}")


_SCIENTIFIC = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")
"""A number in exponent notation without a decimal point (``1e3``, ``1e-3``), which YAML reads as a string."""


def _number(value: Any) -> Any:
    """``value``, or the float it spells if it is a string in exponent notation such as ``1e3``."""
    if isinstance(value, str) and _SCIENTIFIC.fullmatch(value.strip()):
        return float(value)
    return value


def _unknown_key(key: str, name: str, allowed: list[str]) -> ConfigError:
    """The error for key ``name`` (dotted ``key``) not among ``allowed``, naming the closest allowed key
    (or, for a key of another section, that section's)."""
    prefix = key[: -len(str(name))]
    close = difflib.get_close_matches(str(name), allowed, n=1)
    if close:
        hint = f" (did you mean {prefix}{close[0]}?)"
    else:
        elsewhere = [f"{section}.{name}" for section, keys in schema_keys().items() if str(name) in keys]
        hint = f" (did you mean {elsewhere[0]}?)" if elsewhere else ""
    return ConfigError(f"{key}: unknown key{hint}; allowed keys here: {', '.join(allowed)}")


def _build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else str(name)
        if name not in fields:
            raise _unknown_key(key, name, list(fields))
        converted = _coerce(value, hints[name], key)
        lo, hi = fields[name].metadata.get("range", (None, None))
        # a tuple's range applies to each of its values
        for where, v in [(f"{key}[{i}]", v) for i, v in enumerate(converted)] if isinstance(converted, tuple) else [(key, converted)]:
            if lo is not None and v < lo or hi is not None and v > hi:
                raise ConfigError(f"{where}: {v!r} is out of range; allowed: [{lo}, {hi}]")
        kwargs[name] = converted
    config = cls(**kwargs)
    validate = getattr(config, "_validate", None)
    if validate is not None:
        validate(prefix)
    return config


def _set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    node = data
    parts = dotted.split(".")
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{dotted}: {part} is not a section")
        node = child
    node[parts[-1]] = value


def parse_overrides(overrides: list[str]) -> dict[str, Any]:
    """``["a.b=1", "c=[1, 2]"]`` -> nested mapping; values are parsed as YAML."""
    data: dict[str, Any] = {}
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected KEY=VALUE, e.g. loop.budget=200")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as err:
            raise ConfigError(f"{key}: cannot parse value {raw!r} ({err.__class__.__name__})") from None
        _set_dotted(data, key.strip(), value)
    return data


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; an unreadable or malformed file raises :class:`ConfigError`.

    A YAML error is named in one line: ``FILE:LINE:COLUMN`` of the problem and the parser's
    short description of it.
    """
    try:
        raw = Path(path).read_bytes()
    except OSError as err:
        raise ConfigError(f"config file {path}: cannot be read ({err.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"config file {path}: not UTF-8 text (byte {err.start} is {raw[err.start]:#04x}); a config is YAML text") from None
    try:
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        raise ConfigError(f"config file {where}: not valid YAML ({err.problem or err.context})") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"config file {path}: not valid YAML ({type(err).__name__})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: the top level must be a mapping of sections")
    return data


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> Config:
    """Build a validated :class:`Config` from an optional YAML file plus ``KEY=VALUE`` overrides."""
    data = read_yaml(path) if path is not None else {}
    data = _merge(data, parse_overrides(overrides or []))
    return config_from_dict(data)


def config_from_dict(data: dict[str, Any]) -> Config:
    """Validate a nested mapping into a :class:`Config`."""
    return _build(Config, data)


def config_to_dict(config: Any) -> dict[str, Any]:
    """Plain nested mapping (lists for tuples) suitable for YAML/JSON."""

    def plain(value: Any) -> Any:
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    return {
        f.name: config_to_dict(getattr(config, f.name))
        if dataclasses.is_dataclass(getattr(config, f.name))
        else plain(getattr(config, f.name))
        for f in dataclasses.fields(config)
    }


def schema_keys(cls: type = Config) -> dict[str, dict[str, Any]]:
    """Every section of the schema with its keys and their defaults, read from the dataclasses.

    Top-level keys that are not sections (``seed``) are listed under the empty section ``""``.
    """
    out: dict[str, dict[str, Any]] = {"": {}}
    instance = cls()
    for f in dataclasses.fields(cls):
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = config_to_dict(value)
        else:
            out[""][f.name] = value
    return out


def _shown(value: Any) -> str:
    """A default as one would write it in YAML or an override (``false``, ``[50, 50]``, ``0.3927``)."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return "[" + ", ".join(_shown(v) for v in value) + "]"
    return str(value)


def describe_schema(width: int = 100) -> str:
    """The config sections and their keys with defaults (a choice key's allowed values after it), one
    wrapped block per section: the ``--help`` of the CLI, generated from the dataclasses."""
    sections = typing.get_type_hints(Config)
    lines = []
    for section, keys in schema_keys().items():
        hints = typing.get_type_hints(sections[section]) if section else {}
        items = []
        for name, default in keys.items():
            hint = hints.get(name)
            choices = typing.get_args(hint) if typing.get_origin(hint) is Literal else ()
            items.append(f"{name}={_shown(default)}" + (f" ({'|'.join(choices)})" if choices else ""))
        indent = f"  {section}: " if section else "  "
        lines.append(textwrap.fill(", ".join(items), width, initial_indent=indent, subsequent_indent="      ", break_on_hyphens=False))
    return "\n".join(lines)
