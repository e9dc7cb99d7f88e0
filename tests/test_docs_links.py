"""The documents point at things that exist: files, relative links, and the functions they name.

README.md, every page under docs/ (the API reference's included), the examples' README and the
results and benchmark documents are read as text (no jax import): each repository path they
quote in backticks, each relative markdown link, and each ``path.py::name`` reference must
resolve in this checkout, so that a renamed module or function breaks the test, not the reader.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [
    ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")), ROOT / "examples" / "README.md",
    ROOT / "experiments" / "RESULTS.md", *sorted((ROOT / "experiments" / "notes").glob("*.md")),
    ROOT / "benchmarks" / "README.md", ROOT / "benchmarks" / "NOTES.md",
]
TOP_DIRS = ("rfqd_jax/", "tests/", "experiments/", "benchmarks/", "assets/", "docs/", ".ci/")

QUOTED = re.compile(r"`([^`\s]+)`")
LINK = re.compile(r"\]\(([^)\s]+)\)")
DEFINED_AT = re.compile(r"^([\w./-]+\.py)::(\w+)$")


def _ids(paths: list[Path]) -> list[str]:
    return [str(p.relative_to(ROOT)) for p in paths]


def quoted_paths(text: str) -> list[str]:
    """Backticked repository paths (``rfqd_jax/x.py``, ``tests/``, ``a.py::name``) in ``text``, without placeholders."""
    found = []
    for token in QUOTED.findall(text):
        path = token.split("::", 1)[0]
        if path.startswith(TOP_DIRS) and not re.search(r"[<>*{}$]", path):
            found.append(token)
    return found


def relative_links(text: str) -> list[str]:
    """Targets of markdown links that are neither URLs nor in-page anchors, anchors stripped."""
    targets = []
    for target in LINK.findall(re.sub(r"```.*?```", "", text, flags=re.S)):  # code blocks hold no links
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue
        targets.append(target.split("#", 1)[0])
    return targets


def defines(source: str, name: str) -> bool:
    """Whether ``source`` defines ``name`` at module or class level: def, class or assignment."""
    pattern = rf"^\s*(?:async\s+def|def|class)\s+{re.escape(name)}\b|^\s*{re.escape(name)}\s*(?::[^=]*)?="
    return re.search(pattern, source, flags=re.M) is not None


def test_the_documents_are_found():
    names = _ids(DOCUMENTS)
    assert "README.md" in names and "docs/design.md" in names and "docs/paper_map.md" in names


@pytest.mark.parametrize("document", DOCUMENTS, ids=_ids(DOCUMENTS))
def test_quoted_repository_paths_exist(document: Path):
    missing = []
    for token in quoted_paths(document.read_text()):
        path, _, name = token.partition("::")
        target = ROOT / path
        if not target.exists():
            missing.append(token)
        elif name and not defines(target.read_text(), name):
            missing.append(f"{token} (no definition of {name})")
    assert not missing, f"{document.name} names what does not exist: {missing}"


@pytest.mark.parametrize("document", DOCUMENTS, ids=_ids(DOCUMENTS))
def test_relative_links_resolve(document: Path):
    broken = [t for t in relative_links(document.read_text()) if not (document.parent / t).exists()]
    assert not broken, f"{document.name} links to missing files: {broken}"


def test_the_checks_catch_what_they_should(tmp_path: Path):
    """The parsers find a missing path, a missing name and a broken link in a made-up page."""
    page = "see `rfqd_jax/nowhere.py`, `rfqd_jax/arenas.py::no_such_function`, [x](missing.md), [y](https://x.org)"
    assert quoted_paths(page) == ["rfqd_jax/nowhere.py", "rfqd_jax/arenas.py::no_such_function"]
    assert relative_links(page) == ["missing.md"]
    arenas = (ROOT / "rfqd_jax" / "arenas.py").read_text()
    assert defines(arenas, "epsilon") and defines(arenas, "Arena") and defines(arenas, "DEFAULT_COLUMN_CAPACITY")
    assert not defines(arenas, "no_such_function")
    assert quoted_paths("`RUN_DIR/seed<s>/` `tests/<sub>/test_<m>.py` `runs/quickstart/`") == []
