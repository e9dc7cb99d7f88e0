"""Which runs' robots fell and stayed down: the longest stretch of fallen behaviours in each run.

A fall: the torso went below ``world.torso_min_height`` or turned over. Logs since the loop
counts falls hold a ``fell`` column, and the loop resets a robot that fell
``loop.fall_reset_after`` times in a row. Older logs keep only ``valid`` and ``collided`` (the
``discarded_nan`` count rises on a NaN), so there a step that is invalid with neither is a fall
(the table's title says so); those runs never reset a fallen robot: one that stayed down went
on executing gaits, each of them a fall again. Per variant of a sweep
(``<sweep>/<variant>/seed<s>/``, up to ``--budget``) this lists the runs with ``--stretch`` or
more falls in a row, and per variant the falls in all.

    python experiments/falls.py runs/experiments/policy_comparison_cpu10000 --budget 10000 --tag _cpu10000

Writes ``results/falls{tag}.md`` and ``.csv`` (one row per variant x seed).
"""

from __future__ import annotations

import csv
from typing import Any, Sequence

import numpy as np

from common import counter_rose, metrics_to_budget, seed_of, seed_runs, sweep_parser, sweep_variants, write_table

COLUMNS = ["falls", "collided_falls", "longest_stretch", "stretch_from", "stretch_steps_outside"]


def definition(rows: Sequence[dict[str, Any]]) -> str:
    """What :func:`fell` counts as a fall in these rows, for a table's title."""
    if rows and "fell" in rows[0]:
        return "the logged `fell`: torso too low or turned over, with or without a collision"
    return "invalid behaviours without a collision or a NaN"


def fell(rows: Sequence[dict[str, Any]]) -> np.ndarray:
    """(len(rows),) bool: the logged behaviours that fell (older logs: invalid, no collision, no NaN discarded)."""
    if rows and "fell" in rows[0]:
        return np.array([row["fell"] for row in rows], dtype=bool)
    invalid = np.array([not row["valid"] and not row["collided"] for row in rows], dtype=bool)
    return invalid & ~counter_rose(rows, "discarded_nan")


def fall_stats(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """``COLUMNS`` of one run: its falls and those of them that collided (0 in older logs, where a
    fall that collided counts as a collision), the longest stretch of falls in a row, the
    evaluation it began at (0 if none) and how many of its steps ended outside the safe area."""
    down = fell(rows)
    collided = np.array([row["collided"] for row in rows], dtype=bool)
    longest, start, run = 0, 0, 0
    for i, d in enumerate(down):
        run = run + 1 if d else 0
        if run > longest:
            longest, start = run, i - run + 1
    outside = sum(row["end_distance"] <= 0.0 for row in rows[start : start + longest])
    return {
        "falls": float(down.sum()),
        "collided_falls": float((down & collided).sum()),
        "longest_stretch": float(longest),
        "stretch_from": float(rows[start]["evaluation"]) if longest else 0.0,
        "stretch_steps_outside": float(outside),
    }


def main() -> None:
    parser = sweep_parser(__doc__.split("\n\n")[0])
    parser.add_argument("--stretch", type=int, default=50, help="list the runs with at least this many falls in a row")
    args = parser.parse_args()
    lines = [
        "",
        f"| variant | runs | falls (all runs) | of them collided | runs with {args.stretch}+ in a row: seed (from evaluation, falls in a row, of them outside) |",
        "| --- | --- | --- | --- | --- |",
    ]
    args.results.mkdir(parents=True, exist_ok=True)
    with open(args.results / f"falls{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["variant", "seed", *COLUMNS])
        for variant in sweep_variants(args.sweep):
            dirs = seed_runs(args.sweep / variant)
            logs = [metrics_to_budget(d, args.budget) for d in dirs]
            stats = [fall_stats(rows) for rows in logs]
            for d, s in zip(dirs, stats):
                writer.writerow([variant, seed_of(d), *(int(s[k]) for k in COLUMNS)])
            down = [
                f"{seed_of(d)} ({int(s['stretch_from']):,}, {int(s['longest_stretch']):,}, {int(s['stretch_steps_outside']):,})"
                for d, s in zip(dirs, stats)
                if s["longest_stretch"] >= args.stretch
            ]
            total = {k: f"{int(sum(s[k] for s in stats)):,}" for k in ("falls", "collided_falls")}
            lines.append(f"| {variant} | {len(dirs)} | {total['falls']} | {total['collided_falls']} | {', '.join(down) or 'none'} |")
    lines.insert(0, f"Falls ({definition(logs[0])}) in {args.sweep.name} to evaluation {args.budget:,}")
    write_table(args, "falls", lines)


if __name__ == "__main__":
    main()
