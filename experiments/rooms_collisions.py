"""Which of RF-QD's behaviours collide in the rooms, and when (a closer look at fig:environments' runs).

Reads the RF-QD runs of a rooms sweep (``rooms.py``; ``--run-only rf_qd-0,...`` is enough) and
reports, per number of columns, mean ± std over the seeds:

1. the share of behaviours that collided in each window of evaluations: the random ones first,
   then four equal windows (does the rate fall as the model sees more behaviours?);
2. per mode (candidate, recovery, escape), behaviours and their share that collided (after the random ones);
3. for the recovery behaviours, how far from the nearest obstacle they started (the torso centre,
   whose feet reach ``--reach`` m), collided or not.

    python experiments/rooms_collisions.py runs/experiments/rooms_cpu1000 --budget 1000 --tag _cpu1000

Writes ``results/rooms_collisions{tag}.md`` and ``.csv`` (one row per columns x seed).
"""

from __future__ import annotations

import csv
from typing import Any

import numpy as np

from common import mean_std, metrics_to_budget, run_arena, seed_of, seed_runs, sweep_parser, write_table
from rooms import COLUMNS

from rfqd_jax.arenas import signed_distance
from rfqd_jax.config import load_config


def windows(random_init: int, budget: int) -> list[tuple[int, int]]:
    """Evaluation windows ``(first, last)``: the random ones, then four equal windows up to ``budget``."""
    edges = np.linspace(random_init, budget, 5).round().astype(int)
    return [(1, random_init)] + [(int(a) + 1, int(b)) for a, b in zip(edges, edges[1:])]


def window_rates(rows: list[dict[str, Any]], spans: list[tuple[int, int]]) -> list[float]:
    """Per window, the share (%) of its behaviours that collided (NaN for a window with none logged)."""
    rates = []
    for first, last in spans:
        inside = [r["collided"] for r in rows if first <= r["evaluation"] <= last]
        rates.append(100.0 * float(np.mean(inside)) if inside else float("nan"))
    return rates


def mode_counts(rows: list[dict[str, Any]], after: int) -> dict[str, tuple[int, int]]:
    """Per mode, (behaviours, collided) among the evaluations after ``after`` (the random ones)."""
    counts: dict[str, tuple[int, int]] = {}
    for r in rows:
        if r["evaluation"] > after:
            n, c = counts.get(r["mode"], (0, 0))
            counts[r["mode"]] = (n + 1, c + int(r["collided"]))
    return counts


def recovery_starts(rows: list[dict[str, Any]], arena: Any) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) from each recovery behaviour's start to the nearest obstacle, and whether it collided; (R,) each."""
    rec = [r for r in rows if r["mode"] == "recovery"]
    if not rec:
        return np.zeros(0), np.zeros(0, bool)
    starts = np.array([[r["start_x"], r["start_y"]] for r in rec], np.float32)
    return np.asarray(signed_distance(arena, starts)), np.array([r["collided"] for r in rec])


def main() -> None:
    parser = sweep_parser(
        __doc__.split("\n\n")[0], "read every run up to this evaluation",
        "the rooms sweep's run directory (holds rf_qd-<columns>/seed<s>/)",
    )
    parser.add_argument("--reach", type=float, default=0.28, help="how far the feet reach from the torso centre (m)")
    args = parser.parse_args()
    first = sorted(args.sweep.glob("rf_qd-*/seed*/config.yaml"))
    if not first:
        raise SystemExit(f"no RF-QD runs under {args.sweep} (expected rf_qd-<columns>/seed<s>/)")
    random_init = load_config(first[0]).loop.random_init
    spans = windows(random_init, args.budget)
    head = ["columns", "seed"] + [f"collided_{a}_{b}" for a, b in spans]
    head += ["candidates", "candidates_collided", "recoveries", "recoveries_collided", "escapes", "escapes_collided"]
    head += ["recovery_start_median", "recovery_start_median_collided"]
    rate_lines = ["| columns | " + " | ".join(f"{a:,}-{b:,}" for a, b in spans) + " |", "| --- |" + " --- |" * len(spans)]
    mode_lines = [
        "| columns | candidates | collided (%) | recoveries | collided (%) | escapes | collided (%) "
        "| recoveries starting within reach, collided / not (%) | median start distance, collided / not (m) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    args.results.mkdir(parents=True, exist_ok=True)
    with open(args.results / f"rooms_collisions{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(head)
        for n in COLUMNS:
            dirs = seed_runs(args.sweep / f"rf_qd-{n}")
            if not dirs:
                continue
            seeds = len(dirs)
            rates, counts, dist, hit = [], [], [], []
            for d in dirs:
                rows = metrics_to_budget(d, args.budget)
                rates.append(window_rates(rows, spans))
                by_mode = mode_counts(rows, random_init)
                counts.append([*by_mode.get("candidate", (0, 0)), *by_mode.get("recovery", (0, 0)), *by_mode.get("escape", (0, 0))])
                start, collided = recovery_starts(rows, run_arena(d))
                dist.append(start)
                hit.append(collided)
                medians = [float(np.median(start[m])) if m.any() else float("nan") for m in (~collided, collided)]
                writer.writerow([n, seed_of(d)] + [f"{x:.2f}" for x in rates[-1]] + counts[-1] + [f"{x:.3f}" for x in medians])
            rates, counts = np.array(rates), np.array(counts, float)
            rate_lines.append(f"| {n} | " + " | ".join(mean_std(rates[:, i]) for i in range(len(spans))) + " |")
            start, collided = np.concatenate(dist), np.concatenate(hit)
            near = [100 * np.mean(start[m] < args.reach) if m.any() else float("nan") for m in (collided, ~collided)]
            med = [np.median(start[m]) if m.any() else float("nan") for m in (collided, ~collided)]
            share = [100 * counts[:, i + 1] / np.maximum(counts[:, i], 1) for i in (0, 2, 4)]
            mode_lines.append(
                f"| {n} | {mean_std(counts[:, 0])} | {mean_std(share[0])} | {mean_std(counts[:, 2])} | {mean_std(share[1])} "
                f"| {mean_std(counts[:, 4])} | {mean_std(share[2])} | {near[0]:.0f} / {near[1]:.0f} | {med[0]:.2f} / {med[1]:.2f} |"
            )
    write_table(args, "rooms_collisions", [
        f"RF-QD in the rooms, {seeds} seeds, {args.budget:,} evaluations: the share of behaviours that collided "
        "(%, mean ± std over the seeds) per window of evaluations", "", *rate_lines, "",
        f"After the {random_init} random behaviours, per mode (counts and shares per seed, mean ± std; the start "
        f"distances pool the seeds; reach {args.reach} m)", "", *mode_lines,
    ])


if __name__ == "__main__":
    main()
