"""Griffe extension for the API reference: the package's reST markup rendered as Markdown.

The docstrings are Google style with two pieces of reST that Markdown does not know:

* Sphinx roles, ``:func:`add```, ``:class:`~rfqd_jax.world.base.World```, ``:mod:`...```:
  each becomes the name in code, linked to the object's entry where the name resolves in the
  docstring's scope (the object, then its parents) or as a full path. The link is an optional
  cross-reference: a name that is not documented (private, no docstring) stays plain code
  instead of failing the strict build. A leading ``~`` shows the last component only.
* simple tables, rows between lines of ``=====  =====`` (column widths read off the border;
  a row whose first cell is empty continues the row above): each becomes a Markdown table.

Loaded by mkdocs.yml (``extensions`` of the python handler); the docstrings are left as written.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|obj|exc|const):`(~?)([^`]+)`")
_BORDER = re.compile(r"^( *)(=+)((?: +=+)+) *$")


def _objects(obj: griffe.Object) -> Iterator[griffe.Object]:
    """``obj`` and every object it defines (aliases, i.e. imported names, left out)."""
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _objects(member)


def _lookup(scope: griffe.Object, dotted: str) -> griffe.Object | None:
    node: Any = scope
    for part in dotted.split("."):
        try:
            node = node.members[part]
            if node.is_alias:
                node = node.final_target
        except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            return None
    return node


def _resolve(obj: griffe.Object, target: str) -> griffe.Object | None:
    """The object named ``target`` in the scope of ``obj`` (itself, then its parents), else as a full path."""
    scope: griffe.Object | None = obj
    while scope is not None:
        if (found := _lookup(scope, target)) is not None:
            return found
        scope = scope.parent
    root, _, rest = target.partition(".")
    package = obj.package
    if root == package.name:
        return _lookup(package, rest) if rest else package
    return None


def _role(obj: griffe.Object, match: re.Match) -> str:
    short, target = match.group(1) == "~", match.group(2).strip()
    title = target.rsplit(".", 1)[-1] if short else target
    found = _resolve(obj, target)
    if found is None:
        return f"`{title}`"
    return f'<autoref identifier="{found.path}" optional><code>{title}</code></autoref>'


def _cells(line: str, spans: list[tuple[int, int]]) -> list[str]:
    """The cells of one table row; the last column takes the rest of the line."""
    cells = [line[a:b].strip() for a, b in spans[:-1]]
    return [*cells, line[spans[-1][0] :].strip()]


def _table(lines: list[str], spans: list[tuple[int, int]], indent: str) -> list[str]:
    """A reST simple table's lines (borders excluded, header first) as Markdown lines."""
    rows: list[list[str]] = []
    for line in lines:
        if not line.strip():
            continue
        cells = _cells(line, spans)
        if rows and not cells[0]:  # continuation of the row above
            rows[-1] = [f"{a} {b}".strip() for a, b in zip(rows[-1], cells)]
        else:
            rows.append(cells)
    escape = lambda cell: cell.replace("|", "\\|")  # noqa: E731
    out = [indent + "| " + " | ".join(map(escape, rows[0])) + " |", indent + "|" + " --- |" * len(spans)]
    return [*out, *(indent + "| " + " | ".join(map(escape, row)) + " |" for row in rows[1:])]


def _tables(text: str) -> str:
    """``text`` with every reST simple table (three border lines: top, under the header, bottom) in Markdown."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        border = _BORDER.match(lines[i])
        ends = [j for j in range(i + 1, len(lines)) if lines[j] == lines[i]][:2] if border else []
        if len(ends) < 2:
            out.append(lines[i])
            i += 1
            continue
        spans = [(m.start(), m.end()) for m in re.finditer(r"=+", lines[i])]
        header, body = lines[i + 1 : ends[0]], lines[ends[0] + 1 : ends[1]]
        out += ["", *_table(header + body, spans, border.group(1)), ""]
        i = ends[1] + 1
    return "\n".join(out)


class RstMarkup(griffe.Extension):
    """Sphinx roles as optional cross-references and reST simple tables as Markdown tables."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        for obj in _objects(pkg):
            if obj.docstring is not None:
                text = _tables(obj.docstring.value)
                obj.docstring.value = _ROLE.sub(lambda m, obj=obj: _role(obj, m), text)
