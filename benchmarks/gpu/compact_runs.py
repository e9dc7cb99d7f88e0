"""Compact copies of a sweep's run logs: what the experiment scripts' tables and figures read, small
enough to keep in the repository (10 seeds x 10,000 evaluations of a variant: ~35 MB of full logs).

    python3 benchmarks/gpu/compact_runs.py RUNS_DIR DEST [--every 10] [--columns evaluation,qd_score,...]

For every ``<variant>/seed<s>/`` under ``RUNS_DIR`` it writes ``DEST/<variant>/seed<s>/`` with
``metrics.csv`` cut to the rows of every ``--every``-th evaluation and the last row logged, each
float to 7 significant digits (the float32 the runs compute in), only the ``--columns`` the log has
(``evaluation`` always first), and ``archive.npz`` and ``config.yaml`` copied as they are; a batch's
``seeds.yaml`` and ``config.yaml`` beside its seeds are copied too. The last row keeps a run's final
counters exact (the tables read them) and its last evaluation (``finished`` in
``experiments/common.py`` reads it), so a compact run counts as finished exactly where its full log
did. A log that is still being written may end in half a row: that row is left out.
"""

from __future__ import annotations

import argparse
import csv
import io
import shutil
import sys
from pathlib import Path

# the columns that experiments/{rooms,policy_comparison,emitters,table1}.py and rfqd_jax.plots read
COLUMNS = (
    "evaluation", "mode", "x", "y", "start_x", "start_y", "reset", "collided", "fell", "end_distance",
    "disagreement", "coverage", "num_filled", "qd_score", "resets", "steps_outside", "recovery_steps",
    "collisions", "fallbacks", "refills", "fallback_refills", "falls",
)
COPIED = ("archive.npz", "config.yaml", "seeds.yaml")


def _short(value: str) -> str:
    """``value`` as written, or to 7 significant digits if it is a float (not an int or a flag)."""
    try:
        int(value)
        return value
    except ValueError:
        pass
    try:
        return format(float(value), ".7g")
    except ValueError:
        return value


def compact_log(text: str, every: int, columns: tuple[str, ...]) -> str:
    """The CSV ``text`` of a metrics log cut to every ``every``-th evaluation and its last whole row,
    ``columns`` only (in the log's order, ``evaluation`` first)."""
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # half a row, still being written
    rows = list(csv.reader(lines))
    if not rows:
        return ""
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    if "evaluation" not in header:
        raise ValueError("a metrics log without an evaluation column")
    keep = [header.index("evaluation")] + [i for i, name in enumerate(header) if name in columns and name != "evaluation"]
    chosen = [r for r in body if int(r[keep[0]]) % every == 0]
    if body and (not chosen or chosen[-1] is not body[-1]):
        chosen.append(body[-1])
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([header[i] for i in keep])
    writer.writerows([_short(r[i]) for i in keep] for r in chosen)
    return out.getvalue()


def compact_runs(runs: Path, dest: Path, every: int, columns: tuple[str, ...]) -> list[Path]:
    """Compact every ``<variant>/seed<s>/`` of ``runs`` into ``dest`` (see the module); returns the seed directories written."""
    written = []
    for variant in sorted(p for p in runs.iterdir() if p.is_dir()):
        for name in COPIED:
            if (variant / name).exists():
                (dest / variant.name).mkdir(parents=True, exist_ok=True)
                shutil.copy2(variant / name, dest / variant.name / name)
        for seed in sorted(variant.glob("seed*/")):
            log = seed / "metrics.csv"
            if not log.exists():
                continue
            here = dest / variant.name / seed.name
            here.mkdir(parents=True, exist_ok=True)
            (here / "metrics.csv").write_text(compact_log(log.read_text(), every, columns))
            for name in COPIED:
                if (seed / name).exists():
                    shutil.copy2(seed / name, here / name)
            written.append(here)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, help="a sweep's run directory (holds <variant>/seed<s>/)")
    parser.add_argument("dest", type=Path, help="where the compact copies go (same layout)")
    parser.add_argument("--every", type=int, default=10, help="keep the rows of every N-th evaluation (and the last)")
    parser.add_argument("--columns", type=lambda s: tuple(s.split(",")), default=COLUMNS,
                        help=f"the columns kept, those the log has (default {','.join(COLUMNS)})")
    args = parser.parse_args()
    if args.every < 1:
        sys.exit(f"error: --every {args.every}: must be a positive number of evaluations")
    if not args.runs.is_dir():
        sys.exit(f"error: {args.runs} is not a directory (expected a sweep's <variant>/seed<s>/)")
    compact_runs(args.runs, args.dest, args.every, args.columns)


if __name__ == "__main__":
    main()
