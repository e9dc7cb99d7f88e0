"""The API reference: ``mkdocs build --strict`` passes, names the public API, and fails on a broken reference.

mkdocstrings reads the sources with griffe (no import of jax or MuJoCo), so a build takes seconds.
Links from a page to files outside docs/ are info-level for mkdocs (mkdocs.yml);
``tests/test_docs_links.py`` checks that every relative link resolves.
"""

import re
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _build(config: Path, site: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config), "--site-dir", str(site)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )


def test_reference_builds_strictly_and_documents_the_public_api(tmp_path):
    proc = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert proc.returncode == 0, proc.stderr
    assert "WARNING" not in proc.stderr, proc.stderr
    pages = {
        "qd": ["rfqd_jax.qd.repertoire.add", "rfqd_jax.qd.variation.iso_line_dd", "rfqd_jax.qd.map_elites.run"],
        "model": ["rfqd_jax.model.imagination.imagine", "rfqd_jax.model.replay_buffer.add_trajectory"],
        "world": ["rfqd_jax.world.make_world", "rfqd_jax.world.base.World.execute", "rfqd_jax.world.mujoco_world.MujocoWorld"],
        "arenas": ["rfqd_jax.arenas.signed_distance", "rfqd_jax.arenas.build_arena"],
        "algorithms": ["rfqd_jax.algorithms.runner.Runner.step", "rfqd_jax.algorithms.step.choose", "rfqd_jax.algorithms.variants.ALGORITHMS"],
        "config": ["rfqd_jax.config.load_config"],
    }
    for page, anchors in pages.items():
        html = (tmp_path / "site" / "api" / page / "index.html").read_text()
        for anchor in anchors:
            assert f'id="{anchor}"' in html, (page, anchor)
    # a docstring's own text reached the page (not only the headings)
    assert "Signed distance from points to the unsafe set" in (tmp_path / "site" / "api" / "arenas" / "index.html").read_text()
    # docs/_ext/rst_markup.py: a Sphinx role became a link to the object's entry on its page ...
    model = (tmp_path / "site" / "api" / "model" / "index.html").read_text()
    assert re.search(r'<a class="autorefs autorefs-internal"[^>]*href="\.\./state/#rfqd_jax\.state"', model)
    assert ":mod:`" not in model and ":func:`" not in model
    # ... and a reST simple table a Markdown one, continuation rows joined to the row above
    state = (tmp_path / "site" / "api" / "state" / "index.html").read_text()
    assert "<td>[0:1]</td>\n<td>1</td>\n<td>torso height z (m)</td>" in state
    assert re.search(r"<td>input</td>\s*<td>\(46 \+ 18 n,\)</td>\s*<td>.*actions\[t1 - 1\]\]</code> \(actions in time order, 18 each\)</td>", model)


def test_strict_build_fails_on_a_missing_object_and_an_unresolved_cross_reference(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# probe\n\nSee [the archive][rfqd_jax.qd.repertoire.NoSuchThing].\n")
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    config["docs_dir"] = str(docs)
    (plugin,) = [p for p in config["plugins"] if isinstance(p, dict) and "mkdocstrings" in p]
    python = plugin["mkdocstrings"]["handlers"]["python"]
    python["paths"] = [str(ROOT)]
    python["options"]["extensions"] = [str(ROOT / ext) for ext in python["options"]["extensions"]]
    (tmp_path / "mkdocs.yml").write_text(yaml.safe_dump(config))
    proc = _build(tmp_path / "mkdocs.yml", tmp_path / "site")
    assert proc.returncode != 0
    assert "Could not find cross-reference target 'rfqd_jax.qd.repertoire.NoSuchThing'" in proc.stderr, proc.stderr

    (docs / "index.md").write_text("# probe\n\n::: rfqd_jax.qd.no_such_module\n")
    proc = _build(tmp_path / "mkdocs.yml", tmp_path / "site")
    assert proc.returncode != 0
    assert "Could not collect 'rfqd_jax.qd.no_such_module'" in proc.stderr, proc.stderr
