"""MJX is imported without its "Failed to import warp" lines; other lines of an import still show."""

import subprocess
import sys

from rfqd_jax.world.quiet_mjx import import_quietly


def test_only_the_lines_saying_warp_is_not_installed_are_dropped(tmp_path, monkeypatch, capsys):
    (tmp_path / "prints_on_import.py").write_text(
        "print(\"Failed to import warp: No module named 'warp'\")\n"
        "print(\"Failed to import mujoco_warp: No module named 'warp'\")\n"
        "print('Failed to import warp: CUDA driver too old')\n"
        "print('something else')\n"
        "VALUE = 7\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    module = import_quietly("prints_on_import")
    assert module.VALUE == 7
    assert capsys.readouterr().out == "Failed to import warp: CUDA driver too old\nsomething else\n"


def test_importing_the_mjx_world_prints_nothing():
    code = "import rfqd_jax.world.seed_worlds, mujoco.mjx; print('imported')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout == "imported\n" and "warp" not in proc.stderr
