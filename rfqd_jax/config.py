"""One typed schema for every setting, loaded from YAML with command-line overrides.

The schema is :mod:`rfqd_jax.config_schema` (one frozen dataclass per section, imported from
here). :func:`load_config` turns a nested mapping into the schema and raises
:class:`ConfigError` with the dotted key and what is allowed — the CLI prints that one line
and exits non-zero.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, Literal

import yaml

from rfqd_jax.config_schema import (
    ConfigError,
    WorldConfig,
    ControllerConfig,
    TaskConfig,
    ArenaConfig,
    RepertoireConfig,
    VariationConfig,
    ModelConfig,
    ImaginationConfig,
    SelectionConfig,
    LoopConfig,
    ParallelConfig,
    Config,
)  # noqa: F401 (the schema's classes are imported from here)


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
            raise _not_allowed(key, value, allowed)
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


def _not_allowed(key: str, value: Any, allowed: tuple[str, ...]) -> ConfigError:
    """The error for ``value`` of choice key ``key`` not among ``allowed``, naming the closest one."""
    close = difflib.get_close_matches(str(value), allowed, n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    return ConfigError(f"{key}: {value!r} is not allowed{hint}; allowed values: {', '.join(map(str, allowed))}")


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


def _shorthands(cls: type) -> dict[str, tuple[str, tuple[str, ...]]]:
    """The keys of section ``cls`` that set other keys instead of being stored (``selection.priority``)."""
    shorthands = getattr(cls, "_shorthands", None)
    return shorthands() if shorthands is not None else {}


def _build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else str(name)
        if name not in fields:
            raise _unknown_key(key, name, [*_shorthands(cls), *fields])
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
    """Build a validated :class:`Config` from an optional YAML file plus ``KEY=VALUE`` overrides.

    Each source's shorthand keys are expanded before the overrides replace the file's keys
    (:func:`expand_shorthands`): ``selection.priority=safety`` on the command line replaces the
    three weights a file sets, and a weight given on the command line replaces that one weight
    of the prioritisation a file names.
    """
    data = expand_shorthands(read_yaml(path)) if path is not None else {}
    data = _merge(data, expand_shorthands(parse_overrides(overrides or [])))
    return config_from_dict(data)


def expand_shorthands(data: dict[str, Any]) -> dict[str, Any]:
    """A nested mapping of one source with every key that sets others replaced by the keys it sets.

    ``selection.priority`` becomes the three ``selection.*_weight`` keys of its prioritisation
    (:class:`SelectionConfig`); a mapping without such keys is returned as it is.

    Raises:
        ConfigError: an unknown name, or a key it sets given beside it with another value.
    """
    sections = typing.get_type_hints(Config)
    out = dict(data)
    for name, value in data.items():
        expand = getattr(sections.get(name), "_expand", None)
        if expand is not None and isinstance(value, dict):
            out[name] = expand(value, name)
    return out


def config_from_dict(data: dict[str, Any]) -> Config:
    """Validate a nested mapping into a :class:`Config` (its shorthand keys expanded, :func:`expand_shorthands`)."""
    return _build(Config, expand_shorthands(data))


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
