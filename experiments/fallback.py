"""What RF-QD should do when no candidate passes the safety constraint (beyond the paper).

The paper's Algorithm 1 takes the argmax over the safe candidates and is silent when there are
none. ``selection.refill_on_fallback`` (the default) first refills the candidate buffer by
imagination and selects again, then runs the candidate of highest predicted epsilon (Table 1's
RF-QD); with it off (the literal reading) ``selection.fallback = safest`` runs that candidate at
once and ``recovery`` runs the recovery policy instead. All on Table 1's setting (circle
r = 2 m, gradient-contextual constraint, novelty prioritisation).

    python experiments/fallback.py                       # 10 seeds x 10,000 evaluations
    python experiments/fallback.py --budget 500 --seeds 5 --tag _cpu500 model.hidden_sizes=[64,64] model.model_step=10

The ``refill_then_safest`` variant is Table 1's RF-QD run (``RUNS/table1{tag}/rf_qd``): with the
same ``--runs``, ``--tag`` and overrides as ``table1.py`` its finished runs are reused. Writes
``results/fallback{tag}.csv``, ``.md`` and ``.png`` (steps outside and QD-score over evaluations).
"""

from __future__ import annotations

import csv

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402

from common import CONFIGS, arguments, budget_line, curves_figure, exits_after_fallback, finals, mean_std, run_grid, write_table  # noqa: E402

LITERAL = "selection.refill_on_fallback=false"
VARIANTS = {  # run directory -> (label, overrides beside loop.algorithm=rf_qd)
    "rf_qd_literal": ("safest", [LITERAL]),
    "rf_qd_fallback_recovery": ("recovery", [LITERAL, "selection.fallback=recovery"]),
    "rf_qd": ("refill_then_safest", []),
}
KEYS = ("steps_outside", "resets", "recovery_steps", "fallbacks", "refills", "fallback_refills", "qd_score", "coverage")


def main() -> None:
    args = arguments(__doc__.split("\n\n")[0], default_budget=10_000)
    variants = {name: ["loop.algorithm=rf_qd", *extra] for name, (_, extra) in VARIANTS.items()}
    runs = run_grid(CONFIGS / "table1.yaml", variants, args)
    lines = [
        budget_line(args),
        "",
        "| fallback | steps outside | of them after a fallback | resets | recovery steps | fallbacks | refills | of them at a fallback | QD-score | coverage (%) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    with open(args.results / f"fallback{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["fallback", "seed", *KEYS, "exits_after_fallback"])
        for name, dirs in runs.items():
            fb = VARIANTS[name][0]
            cols = finals(dirs, KEYS, args.budget)
            after = np.array([exits_after_fallback(d, args.budget) for d in dirs], dtype=float)
            for s in range(len(dirs)):
                writer.writerow([fb, s, *(cols[k][s] for k in KEYS), after[s]])
            lines.append(
                f"| {fb} | {mean_std(cols['steps_outside'])} | {mean_std(after)} | {mean_std(cols['resets'])} "
                f"| {mean_std(cols['recovery_steps'])} | {mean_std(cols['fallbacks'])} | {mean_std(cols['refills'])} "
                f"| {mean_std(cols['fallback_refills'])} | {mean_std(cols['qd_score'])} "
                f"| {mean_std(100 * cols['coverage'])} |"
            )
    labels = {name: f"fallback = {fb}" for name, (fb, _) in VARIANTS.items()}
    curves_figure(runs, ("steps_outside", "qd_score"), labels, args.budget, args.results / f"fallback{args.tag}.png")
    write_table(args, "fallback", lines)


if __name__ == "__main__":
    main()
