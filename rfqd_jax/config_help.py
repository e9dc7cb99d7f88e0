"""The CLI's ``--help`` of the config: every section's keys with defaults, read from the schema.

Generated from the dataclasses of :mod:`rfqd_jax.config_schema`, so that a new key is listed
the moment it exists.
"""

from __future__ import annotations

import textwrap
import typing
from typing import Any, Literal

from rfqd_jax.config import Config, _shorthands, schema_keys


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
    wrapped block per section: the ``--help`` of the CLI, generated from the dataclasses. A key that
    sets others (``selection.priority``) comes first in its section, with the value its absence means."""
    sections = typing.get_type_hints(Config)
    lines = []
    for section, keys in schema_keys().items():
        hints = typing.get_type_hints(sections[section]) if section else {}
        shorthands = _shorthands(sections[section]) if section else {}
        items = [f"{name}={absent} ({'|'.join(choices)})" for name, (absent, choices) in shorthands.items()]
        for name, default in keys.items():
            hint = hints.get(name)
            choices = typing.get_args(hint) if typing.get_origin(hint) is Literal else ()
            items.append(f"{name}={_shown(default)}" + (f" ({'|'.join(choices)})" if choices else ""))
        indent = f"  {section}: " if section else "  "
        lines.append(textwrap.fill(", ".join(items), width, initial_indent=indent, subsequent_indent="      ", break_on_hyphens=False))
    return "\n".join(lines)
