"""README.md's library example runs as written and prints what the run holds.

The example is the first fenced ``python`` block under the heading "Using it as a library"; it is
executed unchanged, on real MuJoCo gaits, and its objects are checked against the run's log.
Its small settings are :data:`tests.helpers.TINY`, so its programs come from the persistent cache.
"""

import contextlib
import io
import math
import re
from pathlib import Path

import numpy as np

from tests.helpers import TINY

README = Path(__file__).resolve().parents[1] / "README.md"


def library_example(text: str) -> str:
    """The first ```python block after the heading "## Using it as a library" of ``text``."""
    section = text.split("\n## Using it as a library\n", 1)
    assert len(section) == 2, "README.md has no '## Using it as a library' section"
    block = re.search(r"^```python\n(.*?)^```$", section[1], flags=re.S | re.M)
    assert block is not None, "the library section of README.md has no ```python block"
    return block.group(1)


def test_the_library_example_runs_and_reports_the_archive():
    code = library_example(README.read_text())
    namespace: dict = {"__name__": "readme_example"}
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, str(README), "exec"), namespace)
    assert namespace["small"] == TINY, "keep the example's settings equal to tests.helpers.TINY (shared compilations)"

    runner, rows, stats = namespace["runner"], namespace["rows"], namespace["stats"]
    assert runner.evaluation == 12 and [row["evaluation"] for row in rows] == list(range(1, 13))
    assert [row["mode"] for row in rows[:8]] == ["random"] * 8
    assert {row["mode"] for row in rows[8:]} <= {"candidate", "recovery", "escape", "variation"}
    assert any(row["mode"] == "candidate" for row in rows[8:]), "no imagined candidate was executed"

    fitnesses = np.asarray(namespace["archive"].fitnesses)
    filled = np.isfinite(fitnesses)
    last = rows[-1]
    assert int(stats.num_filled) == filled.sum() == last["num_filled"] > 0
    assert math.isclose(float(stats.qd_score), float(np.sum(fitnesses[filled] + np.pi)), rel_tol=1e-5)
    assert math.isclose(float(stats.qd_score), last["qd_score"], rel_tol=1e-6)
    # the circle arena of radius 2 m: the distance to the unsafe set is 2 - |xy| of the robot's last end pose
    x, y = last["x"], last["y"]
    lines = printed.getvalue().splitlines()
    assert len(lines) == 12 + 4
    assert lines[11].split()[:2] == ["12", last["mode"]]
    distance = float(lines[-2].rsplit(" ", 1)[1])
    assert math.isclose(distance, 2.0 - math.hypot(x, y), abs_tol=1e-5)
    assert lines[-1].split() == ["resets:", str(last["resets"]), "steps", "outside:", str(last["steps_outside"])]
    assert lines[-4] == f"{filled.sum()} cells filled, QD-score {float(stats.qd_score):.2f}"
