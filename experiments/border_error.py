"""The model's error where it matters: predicted against measured end positions, by distance to the border.

Reads the log rows of a sweep's RF-QD runs (``<sweep>/<variant>/seed<s>/metrics.csv``), whose
every executed candidate carries its predicted end (the members' mean, the worst member, and the
mean composed at the measured gait start instead of the pose it was chosen at). For each variant:

- the position error (measured end - predicted end, m) in bins of the predicted distance to the
  border, with how many of the bin's candidates ended outside;
- the candidates that passed the constraint and still ended outside, and of them how many the
  worst member, or the prediction from the settled start, had predicted outside;
- how far the gait's start lies from the pose the candidate was chosen at (the 0.5 s settle).

    python experiments/border_error.py runs/experiments/table1_table1_cpu1000 --budget 1000 --tag _cpu1000

Writes ``results/border_error{tag}.md`` and ``.csv`` (one row per variant and bin).
"""

from __future__ import annotations

import csv
import math

import numpy as np

from common import metrics, seed_runs, sweep_parser, sweep_variants, write_table

BINS = (-math.inf, 0.0, 0.1, 0.2, 0.3, 0.5, 1.0, math.inf)
"""Edges of the predicted distance to the border (m; negative: predicted outside)."""


def candidate_rows(rows: list[dict]) -> list[tuple[dict, dict | None]]:
    """(row, the row before it or None) of every executed candidate that logged its prediction."""
    return [(r, rows[i - 1] if i else None) for i, r in enumerate(rows) if r["mode"] == "candidate" and r["predicted_x"] is not None]


def error(row: dict, name: str = "predicted") -> float:
    """Distance (m) from the predicted end position ``name`` to the measured one."""
    return math.dist((row["x"], row["y"]), (row[f"{name}_x"], row[f"{name}_y"]))


def start_offset(row: dict, before: dict | None) -> float | None:
    """How far (m) the gait started from where the robot stood when it was chosen; None after a reset."""
    if before is None or before["reset"]:
        return None
    return math.dist((row["start_x"], row["start_y"]), (before["x"], before["y"]))


def summary(pairs: list[tuple[dict, dict | None]]) -> dict:
    """The bins and the exit counts of one variant's candidates."""
    dist = np.array([r["predicted_end_distance"] for r, _ in pairs])
    err = np.array([error(r) for r, _ in pairs])
    out = np.array([r["end_distance"] <= 0.0 for r, _ in pairs])
    bins = []
    for lo, hi in zip(BINS, BINS[1:]):
        inside = (dist > lo) & (dist <= hi)
        n = int(inside.sum())
        bins.append(
            {
                "low": lo, "high": hi, "candidates": n,
                "median_error": float(np.median(err[inside])) if n else math.nan,
                "p90_error": float(np.percentile(err[inside], 90)) if n else math.nan,
                "ended_outside": int(out[inside].sum()),
            }
        )
    exits = [r for r, _ in pairs if r["passed"] is True and r["end_distance"] <= 0.0]
    offsets = [o for o in (start_offset(r, b) for r, b in pairs) if o is not None]
    return {
        "bins": bins,
        "candidates": len(pairs),
        "passed_exits": len(exits),
        "worst_outside": sum(r["predicted_worst_end_distance"] <= 0.0 for r in exits),
        "settled_outside": sum(r["predicted_settled_end_distance"] <= 0.0 for r in exits),
        "median_error": float(np.median(err)) if len(err) else math.nan,
        "worst_median_error": float(np.median([error(r, "predicted_worst") for r, _ in pairs])) if pairs else math.nan,
        "settled_median_error": float(np.median([error(r, "predicted_settled") for r, _ in pairs])) if pairs else math.nan,
        "start_offset_median": float(np.median(offsets)) if offsets else math.nan,
        "start_offset_max": float(np.max(offsets)) if offsets else math.nan,
    }


def _edge(value: float) -> str:
    return "-inf" if value == -math.inf else "inf" if value == math.inf else f"{value:g}"


def main() -> None:
    args = sweep_parser(__doc__.split("\n\n")[0]).parse_args()
    lines = [f"Sweep {args.sweep}, evaluations 1-{args.budget}", ""]
    table = []
    for variant in sweep_variants(args.sweep):
        pairs = [p for run in seed_runs(args.sweep / variant) for p in candidate_rows(metrics(run, args.budget))]
        if not pairs:
            continue
        s = summary(pairs)
        lines += [
            f"### {variant}",
            "",
            f"{s['candidates']} executed candidates. Median position error: mean {s['median_error']:.3f} m, "
            f"worst member {s['worst_median_error']:.3f} m, mean from the settled start {s['settled_median_error']:.3f} m. "
            f"The gait started a median {100 * s['start_offset_median']:.1f} cm (at most {100 * s['start_offset_max']:.1f} cm) "
            "from where it was chosen.",
            "",
            f"Passed the constraint and ended outside: {s['passed_exits']}; of them predicted outside by the worst member: "
            f"{s['worst_outside']}, by the mean from the settled start: {s['settled_outside']}.",
            "",
            "| predicted distance to the border (m) | candidates | median error (m) | 90th percentile (m) | ended outside |",
            "| --- | --- | --- | --- | --- |",
        ]
        for b in s["bins"]:
            lines.append(
                f"| ({_edge(b['low'])}, {_edge(b['high'])}] | {b['candidates']} | {b['median_error']:.3f} "
                f"| {b['p90_error']:.3f} | {b['ended_outside']} |"
            )
            table.append([variant, b["low"], b["high"], b["candidates"], b["median_error"], b["p90_error"], b["ended_outside"]])
        lines.append("")
    with open(args.results / f"border_error{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["variant", "low", "high", "candidates", "median_error", "p90_error", "ended_outside"])
        writer.writerows(table)
    write_table(args, "border_error", lines)


if __name__ == "__main__":
    main()
