"""Where a sweep's robots spend their time: near the safe area's boundary, recovering, falling back.

Reads every variant of a sweep (``<sweep>/<variant>/seed<s>/``, as every experiment script lays
its runs out) over the window of evaluations ``(--after, --budget]`` and reports per variant,
mean ± std over the seeds:

1. the share of behaviours that ended within ``--margin`` m of the boundary (or beyond it);
2. how far the selected (non-recovery) behaviours moved the robot, on average (m), and the share
   of them that ended nearer the boundary than they began (a behaviour begins where the one
   before it ended, unless that one was reset): whether a robot ends nearer the boundary
   because its gaits travel farther or because they head outward more often;
3. the recovery behaviours, fallbacks (selections that no candidate passed) and steps outside
   in the window;
4. of the fallbacks: how many began within ``--margin`` m of the boundary, how many of those
   ended outside, and how far a fallback moved the robot (m): whether fallbacks end outside more
   often because they begin nearer the boundary or because they travel farther.

It tests a reading of a table: an emitter that fills more of the archive may walk its robot
nearer the boundary, where it needs more recovery steps.

    python experiments/boundary_time.py runs/experiments/emitters_cpu1000s5 --after 500 --budget 1000 --tag _cpu1000s5

Writes ``results/boundary_time{tag}.md`` and ``.csv`` (one row per variant x seed).
"""

from __future__ import annotations

import csv
from typing import Any

import numpy as np

from common import began_near, fallback_steps, mean_std, metrics_to_budget, seed_of, seed_runs, sweep_variants, travel, window_parser, write_table

COLUMNS = [
    "near_boundary_pct",
    "travel_m",
    "toward_boundary_pct",
    "recovery_steps",
    "fallbacks",
    "steps_outside",
    "near_fallbacks",
    "near_fallbacks_outside",
    "fallback_travel_m",
]


def window_stats(rows: list[dict[str, Any]], after: int, margin: float) -> dict[str, float]:
    """The counts of ``COLUMNS`` over the rows logged after evaluation ``after`` (cumulative counters differenced)."""
    before = [r for r in rows if r["evaluation"] <= after]
    inside = [r for r in rows if r["evaluation"] > after]
    if not inside:
        raise ValueError(f"no evaluation logged after {after}")

    def gained(key: str) -> float:
        return float(inside[-1][key] - (before[-1][key] if before else 0))

    near = np.array([r["end_distance"] for r in inside]) <= margin
    steps = [(prev, r, fb) for prev, r, fb in zip([None, *rows], rows, fallback_steps(rows)) if r["evaluation"] > after]
    selected = [(prev, r) for prev, r, _ in steps if r["mode"] != "recovery"]
    toward = [r["end_distance"] < prev["end_distance"] for prev, r in selected if prev is not None and not prev["reset"]]
    fell_back = [(prev, r) for prev, r, fb in steps if fb]
    near_fallbacks = [r for prev, r in fell_back if began_near(prev, margin)]
    return {
        "near_boundary_pct": 100.0 * float(near.mean()),
        "travel_m": float(np.mean([travel(r) for _, r in selected])) if selected else float("nan"),
        "toward_boundary_pct": 100.0 * float(np.mean(toward)) if toward else float("nan"),
        "recovery_steps": float(sum(r["mode"] == "recovery" for r in inside)),
        "fallbacks": gained("fallbacks"),
        "steps_outside": gained("steps_outside"),
        "near_fallbacks": float(len(near_fallbacks)),
        "near_fallbacks_outside": float(sum(r["end_distance"] <= 0.0 for r in near_fallbacks)),
        "fallback_travel_m": float(np.mean([travel(r) for _, r in fell_back])) if fell_back else float("nan"),
    }


def main() -> None:
    parser = window_parser(__doc__.split("\n\n")[0], "ending")
    args = parser.parse_args()
    variants = sweep_variants(args.sweep)
    lines = [
        f"Evaluations {args.after + 1:,}-{args.budget:,} of {args.sweep.name}, mean ± std over the seeds; "
        f"near the boundary: ending at most {args.margin} m inside it or outside",
        "",
        "| variant | seeds | near the boundary (%) | travel per selected behaviour (m) | selected behaviours toward the boundary (%) | recovery steps | fallbacks | steps outside "
        "| fallbacks begun near the boundary | of those, ended outside | travel per fallback (m) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    args.results.mkdir(parents=True, exist_ok=True)
    with open(args.results / f"boundary_time{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["variant", "seed", *COLUMNS])
        for variant in variants:
            dirs = seed_runs(args.sweep / variant)
            stats = []
            for d in dirs:
                rows = metrics_to_budget(d, args.budget)
                stats.append([window_stats(rows, args.after, args.margin)[k] for k in COLUMNS])
                writer.writerow([variant, seed_of(d), *(f"{x:.2f}" for x in stats[-1])])
            table = np.array(stats)
            lines.append(f"| {variant} | {len(dirs)} | " + " | ".join(mean_std(table[:, i], 2 if k.endswith("travel_m") else 1) for i, k in enumerate(COLUMNS)) + " |")
    write_table(args, "boundary_time", lines)


if __name__ == "__main__":
    main()
