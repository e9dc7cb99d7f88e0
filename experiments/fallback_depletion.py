"""Fallbacks by how far their candidate buffer was spent: does the paper's fallback fail as the buffer empties?

When no candidate passes the safety constraint the policy falls back to the candidate predicted
safest. It can only pick from what is left in the buffer: right after a refill, every new gait
that imagination produced; many selections later, the few that were never chosen. This script
groups a sweep's fallbacks (``<sweep>/<variant>/seed<s>/``, over evaluations ``(--after,
--budget]``) by how spent their buffer was (``--edges``): with ``--measure since_refill`` (the
default) by how many selections had drawn from it since its last refill, with ``--measure
buffer`` by how many candidates it held when the step chose (logs with the ``candidates``
column). It reports per variant and group, pooled over the seeds:

1. the selections made at that depletion and the share of them that fell back;
2. the fallbacks begun within ``--margin`` m of the boundary, and the share of those that ended
   outside (where a fallback is most needed and fails);
3. how far a fallback moved the robot (m).

Logs before the ``candidates`` column (the gaits left in the buffer after each choice) do not
hold the buffer's size, so for them the count of selections since the refill is the only
measure; refills fill the buffer to different sizes, so the two measures differ. With
``selection.refill_on_fallback`` every fallback comes right after a refill (``since_refill``
group 0); where that refill found nothing new the old buffer stays, and is counted from 0 there
all the same (``buffer`` counts what it holds).

    python experiments/fallback_depletion.py runs/experiments/policy_comparison_cpu10000 --budget 10000 --tag _cpu10000
    python experiments/fallback_depletion.py runs/experiments/policy_comparison_cpu1000 --budget 1000 --measure buffer --tag _cpu1000_buffer

Writes ``results/fallback_depletion{tag}.md`` and ``.csv`` (one row per variant x seed x group).
"""

from __future__ import annotations

import csv
from typing import Any, Sequence

import numpy as np

from common import began_near, counter_rose, fallback_steps, metrics_to_budget, seed_of, seed_runs, sweep_variants, travel, window_parser, write_table

COLUMNS = ["selections", "fallbacks", "near_fallbacks", "near_fallbacks_outside", "fallback_travel_m"]


def selections_since_refill(rows: Sequence[dict[str, Any]]) -> np.ndarray:
    """(len(rows),) int: how many selections had drawn from the buffer a step chose from since its last refill.

    A step whose ``refills`` count rose chose from a fresh buffer (0). Candidate steps, fallbacks
    among them, take their choice out of the buffer; a fallback to a recovery move, a random
    initialisation or a variation step leaves it as it was.
    """
    since = np.zeros(len(rows), dtype=int)
    count = 0
    for i, (row, fresh) in enumerate(zip(rows, counter_rose(rows, "refills"))):
        count = 0 if fresh else count
        since[i] = count
        count += row["mode"] == "candidate"
    return since


def buffer_sizes(rows: Sequence[dict[str, Any]]) -> np.ndarray:
    """(len(rows),) int: the candidates in the buffer a step chose from: what it left there (the
    ``candidates`` column) and the one a candidate step took out."""
    if rows and "candidates" not in rows[0]:
        raise ValueError("this log has no candidates column (runs before it): use --measure since_refill")
    return np.array([row["candidates"] + (row["mode"] == "candidate") for row in rows], dtype=int)


MEASURES = {"since_refill": selections_since_refill, "buffer": buffer_sizes}
LABELS = {"since_refill": "selections since the buffer's refill", "buffer": "candidates in the buffer"}


def group_stats(
    rows: Sequence[dict[str, Any]], after: int, margin: float, edges: Sequence[int], measure: str = "since_refill"
) -> list[dict[str, float]]:
    """Per group ``[edges[g], edges[g + 1])`` of the ``measure`` (:data:`MEASURES`; the last group open), the
    ``COLUMNS`` over the steps after evaluation ``after``: counts, and the mean travel of the fallbacks (NaN if none)."""
    spent = MEASURES[measure](rows)
    fell = fallback_steps(rows)
    group = np.searchsorted(np.asarray(edges), spent, side="right") - 1
    stats = [{k: 0.0 for k in COLUMNS} for _ in edges]
    moved: list[list[float]] = [[] for _ in edges]
    for prev, row, g, fb in zip([None, *rows], rows, group, fell):
        if row["evaluation"] <= after or not (fb or row["mode"] == "candidate"):
            continue
        stats[g]["selections"] += 1
        if fb:
            stats[g]["fallbacks"] += 1
            moved[g].append(travel(row))
            if began_near(prev, margin):
                stats[g]["near_fallbacks"] += 1
                stats[g]["near_fallbacks_outside"] += row["end_distance"] <= 0.0
    for s, m in zip(stats, moved):
        s["fallback_travel_m"] = float(np.mean(m)) if m else float("nan")
    return stats


def _share(part: float, whole: float) -> str:
    """``part`` as a percentage of ``whole``; ``n/a`` where ``whole`` is 0."""
    return f"{100.0 * part / whole:.1f}" if whole else "n/a"


def group_names(edges: Sequence[int]) -> list[str]:
    """``0``, ``1-4``, ..., ``40+``: the groups of ``edges`` as the table names them."""
    names = [f"{lo}" if hi == lo + 1 else f"{lo}-{hi - 1}" for lo, hi in zip(edges, edges[1:])]
    return [*names, f"{edges[-1]}+"]


def main() -> None:
    parser = window_parser(__doc__.split("\n\n")[0], "begun")
    parser.add_argument("--measure", choices=sorted(MEASURES), default="since_refill", help="how spent a buffer is (see above)")
    parser.add_argument("--edges", type=int, nargs="+", default=[0, 1, 5, 10, 20, 40], help="first value of each group, rising from 0")
    args = parser.parse_args()
    if args.edges[0] != 0 or any(b <= a for a, b in zip(args.edges, args.edges[1:])):
        parser.error(f"--edges must rise strictly from 0, got {args.edges}")
    variants = sweep_variants(args.sweep)
    names = group_names(args.edges)
    lines = [
        f"Evaluations {args.after + 1:,}-{args.budget:,} of {args.sweep.name}, pooled over the seeds; "
        f"near the boundary: begun at most {args.margin} m inside it",
        "",
        f"| variant | seeds | {LABELS[args.measure]} | selections | of those, fell back (%) "
        "| fallbacks begun near the boundary | of those, ended outside (%) | travel per fallback (m) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    args.results.mkdir(parents=True, exist_ok=True)
    with open(args.results / f"fallback_depletion{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["variant", "seed", args.measure, *COLUMNS])
        for variant in variants:
            dirs = seed_runs(args.sweep / variant)
            try:
                per_seed = [group_stats(metrics_to_budget(d, args.budget), args.after, args.margin, args.edges, args.measure) for d in dirs]
            except ValueError as err:
                raise SystemExit(f"error: {args.sweep / variant}: {err}") from None
            for d, stats in zip(dirs, per_seed):
                for name, s in zip(names, stats):
                    writer.writerow([variant, seed_of(d), name, *(f"{s[k]:.3f}" if k.endswith("_m") else int(s[k]) for k in COLUMNS)])
            for g, name in enumerate(names):
                total = {k: sum(stats[g][k] for stats in per_seed) for k in COLUMNS[:-1]}
                distance = sum(stats[g]["fallback_travel_m"] * stats[g]["fallbacks"] for stats in per_seed if stats[g]["fallbacks"])
                mean_travel = f"{distance / total['fallbacks']:.2f}" if total["fallbacks"] else "n/a"
                lines.append(
                    f"| {variant} | {len(dirs)} | {name} | {int(total['selections']):,} | {_share(total['fallbacks'], total['selections'])} "
                    f"| {int(total['near_fallbacks']):,} | {_share(total['near_fallbacks_outside'], total['near_fallbacks'])} | {mean_travel} |"
                )
    write_table(args, "fallback_depletion", lines)


if __name__ == "__main__":
    main()
