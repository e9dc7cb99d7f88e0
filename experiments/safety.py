"""Safety beyond the paper: the fallback's refill and the risk-aware constraints, in three arenas.

RF-QD with the paper's literal fallback (``selection.refill_on_fallback=false``), with the
default refill, and with the refill and a risk-aware constraint (``selection.risk``:
``worst_member``; ``lcb`` at ``kappa`` 1 and 2), in Table 1's circle (r = 2 m) and two harder
settings: a circle of r = 1.25 m, and Table 1's robot in a 4 x 4 m room of 10 columns (the rooms
experiment's room, with Table 1's gradient-contextual constraint and novelty prioritisation).
``refill_retrain_10`` and ``refill_retrain_1`` retrain the model every 10 evaluations and after
every one (Algorithm 1's cadence) instead of the config's.

    python experiments/safety.py                       # 10 seeds x 10,000 evaluations
    python experiments/safety.py --budget 1000 --seeds 5 --tag _cpu1000 $SMALL --settings circle_1.25

Writes ``results/safety{tag}.csv`` (per seed) and ``results/safety{tag}.md`` (with ``--settings``
short of all three, ``safety_<settings>{tag}``): steps outside,
collisions (the room's columns), resets, the steps outside of candidates that had passed the constraint, fallbacks, recovery
steps, QD-score and coverage, and the QD-score against the refill variant's in the same setting.
"""

from __future__ import annotations

import csv

import numpy as np

from common import CONFIGS, add_subset, arguments, budget_line, finals, mean_std, metrics, run_grid, write_table

SETTINGS = {  # name -> (config, overrides): the paper's and two harder ones
    "table1": ("table1.yaml", []),
    "circle_1.25": ("table1.yaml", ["arena.radius=1.25"]),
    "room_10": (
        "table1.yaml",
        [
            "arena.kind=room", "arena.room_size=4.0", "arena.num_columns=10", "arena.column_radius=0.15",
            "arena.column_clearance=0.4", "arena.beta=0.3",
        ],
    ),
}
VARIANTS = {  # run directory -> overrides beside loop.algorithm=rf_qd
    "literal": ["selection.refill_on_fallback=false"],
    "refill": [],
    "worst_member": ["selection.risk=worst_member"],
    "lcb_1": ["selection.risk=lcb", "selection.kappa=1.0"],
    "lcb_2": ["selection.risk=lcb", "selection.kappa=2.0"],
    # the tightest: a bound at kappa 2, and the recovery policy where still no candidate passes after the refill
    "lcb_2_recovery": ["selection.risk=lcb", "selection.kappa=2.0", "selection.fallback=recovery"],
    # Algorithm 1 retrains after every real evaluation; the configs every 500 (a CPU run's overrides, 50)
    "refill_retrain_10": ["loop.retrain_every=10"],
    "refill_retrain_1": ["loop.retrain_every=1"],
}
KEYS = ("steps_outside", "collisions", "resets", "fallbacks", "recovery_steps", "qd_score", "coverage")


def passed_but_outside(rows: list[dict]) -> int:
    """Steps that ended outside the safe region after a candidate that had passed the constraint."""
    return sum(1 for r in rows if r["passed"] is True and r["end_distance"] <= 0.0)


def main() -> None:
    def extra(parser):
        add_subset(parser, "--settings", list(SETTINGS), "setting")
        add_subset(parser, "--variants", list(VARIANTS), "variant")

    args = arguments(__doc__.split("\n\n")[0], default_budget=10_000, extra=extra)
    lines = [budget_line(args), ""]
    header = ["setting", "variant", "seed", *KEYS, "passed_but_outside"]
    rows_out = []
    for setting in args.settings:
        config, setting_overrides = SETTINGS[setting]
        tag = args.tag
        args.tag = f"_{setting}{tag}"
        variants = {v: ["loop.algorithm=rf_qd", *setting_overrides, *VARIANTS[v]] for v in args.variants}
        runs = run_grid(CONFIGS / config, variants, args)
        args.tag = tag
        lines += [
            f"### {setting}",
            "",
            "| variant | steps outside | of them after a passing candidate | collisions | resets | fallbacks | recovery steps | QD-score | x refill's | coverage (%) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        cols = {name: finals(dirs, KEYS, args.budget) for name, dirs in runs.items()}
        base = np.mean(cols["refill"]["qd_score"]) if "refill" in cols else np.nan
        for name, dirs in runs.items():
            c = cols[name]
            passed_out = np.array([passed_but_outside(metrics(d, args.budget)) for d in dirs], float)
            for s in range(len(dirs)):
                rows_out.append([setting, name, s, *(c[k][s] for k in KEYS), passed_out[s]])
            lines.append(
                f"| {name} | {mean_std(c['steps_outside'])} | {mean_std(passed_out)} | {mean_std(c['collisions'])} | {mean_std(c['resets'])} "
                f"| {mean_std(c['fallbacks'])} | {mean_std(c['recovery_steps'])} | {mean_std(c['qd_score'])} "
                f"| {np.mean(c['qd_score']) / base:.2f} | {mean_std(100 * c['coverage'])} |"
            )
        lines.append("")
    stem = "safety" if set(args.settings) == set(SETTINGS) else "_".join(["safety", *args.settings])
    with open(args.results / f"{stem}{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows_out)
    write_table(args, stem, lines)


if __name__ == "__main__":
    main()
