"""fig:policy_comparison (paper section 5.2): final coverage against recovery steps.

    python experiments/policy_comparison.py                 # 25 variants x 10 seeds x 10,000 evaluations
    python experiments/policy_comparison.py --budget 300 --seeds 2 --tag _cpu300 model.hidden_sizes=[64,64] model.model_step=10
    python experiments/policy_comparison.py --priorities novelty ...   # the paper's main comparison: 5 of the 25 variants
    python experiments/policy_comparison.py --constraints gradient_contextual ...   # one constraint under every prioritisation

Writes ``results/policy_comparison{tag}.csv``, ``.md`` and ``.png``. The tables count fallbacks too:
the evaluations at which no candidate passed the constraint (what ``selection.fallback`` then ran).
"""

from __future__ import annotations

import argparse
import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from common import CONFIGS, add_subset, arguments, final, mean_std, run_grid, write_table  # noqa: E402

CONSTRAINTS = ("minimal", "contextual", "gradient_minimal", "gradient_contextual", "soft")
PRIORITIES = {  # (safety, disagreement, novelty) weights
    "novelty": (0.0, 0.0, 1.0),
    "high_disagreement": (0.0, 1.0, 0.0),
    "low_disagreement": (0.0, -1.0, 0.0),
    "safety": (1.0, 0.0, 0.0),
    "safety_low_disagreement": (1.0, -1.0, 0.0),
}


def _subsets(parser: argparse.ArgumentParser) -> None:
    """The script's own flags: ``--constraints`` and ``--priorities`` pick a part of the grid."""
    add_subset(parser, "--constraints", CONSTRAINTS, "constraint")
    add_subset(parser, "--priorities", PRIORITIES, "prioritisation")


def main() -> None:
    args = arguments(__doc__.split("\n\n")[0], default_budget=10_000, extra=_subsets)
    weights = {p: PRIORITIES[p] for p in args.priorities}  # in the flag's order
    variants = {
        f"{c}-{p}": [
            f"selection.constraint={c}", f"selection.safety_weight={w[0]}",
            f"selection.disagreement_weight={w[1]}", f"selection.novelty_weight={w[2]}",
        ]
        for c in args.constraints
        for p, w in weights.items()
    }
    runs = run_grid(CONFIGS / "policy_comparison.yaml", variants, args)
    lines = [
        "| constraint | prioritisation | final coverage (%) | recovery steps | steps outside | fallbacks |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    fig, ax = plt.subplots(figsize=(7, 5))
    markers = dict(zip(PRIORITIES, "os^vD"))  # one marker per prioritisation in every figure
    keys = ("coverage", "recovery_steps", "steps_outside", "fallbacks")
    with open(args.results / f"policy_comparison{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["constraint", "priority", "seed", *keys])
        for name, dirs in runs.items():
            constraint, priority = name.split("-")
            cov, rec, out, fallbacks = values = [final(dirs, k, args.budget) for k in keys]
            for s in range(len(dirs)):
                writer.writerow([constraint, priority, s, *(v[s] for v in values)])
            lines.append(
                f"| {constraint} | {priority} | {mean_std(100 * cov)} | {mean_std(rec)} | {mean_std(out)} | {mean_std(fallbacks)} |"
            )
            colour = f"C{CONSTRAINTS.index(constraint)}"
            ax.errorbar(rec.mean(), 100 * cov.mean(), xerr=rec.std(), yerr=100 * cov.std(), fmt=markers[priority], color=colour, alpha=0.8)
    for c in args.constraints:
        ax.plot([], [], "s", color=f"C{CONSTRAINTS.index(c)}", label=c)
    for p in args.priorities:
        ax.plot([], [], markers[p], color="0.4", label=p)
    ax.set_xlabel("recovery steps")
    ax.set_ylabel("final coverage (%)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.results / f"policy_comparison{args.tag}.png", dpi=120)
    write_table(args, "policy_comparison", lines)


if __name__ == "__main__":
    main()
