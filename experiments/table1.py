"""Table 1, fig:trajectory and fig:baselines_performance (paper section 5.1).

    python experiments/table1.py                        # full: 10,000 evaluations x 10 seeds
    python experiments/table1.py --budget 300 --seeds 3 --tag _cpu300 model.hidden_sizes=[64,64] model.model_step=10

RF-QD runs with the package's defaults, refilling its candidate buffer before a fallback; the
paper's literal reading (no refill) is ``fallback.py``'s ``safest`` variant.

Writes ``results/table1{tag}.md`` (resets, steps outside, recovery steps: mean ± std over
seeds, beside the paper's), ``results/table1{tag}.csv``, ``results/fig_trajectory{tag}.png``
and ``results/fig_baselines_performance{tag}.png``.
"""

from __future__ import annotations

import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from common import CONFIGS, arguments, budget_line, curves_figure, finals, mean_std, metrics, run_arena, run_grid, write_table  # noqa: E402

from rfqd_jax.plots import draw_trajectory  # noqa: E402

PAPER = {
    "vanilla_qd": ("54.0 ± 4.2", "908.0 ± 74.1", "n/a"),
    "da_qd": ("114.0 ± 17.8", "1039.5 ± 51.0", "n/a"),
    "rf_qd": ("0.0 ± 0.0", "1.0 ± 2.8", "3.5 ± 9.9"),
}
LABEL = {"vanilla_qd": "Vanilla-QD", "da_qd": "DA-QD", "rf_qd": "RF-QD"}


def main() -> None:
    args = arguments(__doc__.split("\n\n")[0], default_budget=10_000)
    runs = run_grid(CONFIGS / "table1.yaml", {alg: [f"loop.algorithm={alg}"] for alg in PAPER}, args)
    lines = [
        budget_line(args),
        "",
        "| variant | resets | steps outside | recovery steps | paper resets | paper steps outside | paper recovery |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    with open(args.results / f"table1{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["variant", "seed", "resets", "steps_outside", "recovery_steps", "qd_score", "coverage"])
        for alg, dirs in runs.items():
            cols = finals(dirs, ("resets", "steps_outside", "recovery_steps", "qd_score", "coverage"), args.budget)
            for s in range(len(dirs)):
                writer.writerow([alg, s] + [cols[k][s] for k in cols])
            rec = mean_std(cols["recovery_steps"]) if alg == "rf_qd" else "n/a"
            lines.append(
                f"| {LABEL[alg]} | {mean_std(cols['resets'])} | {mean_std(cols['steps_outside'])} | {rec} | "
                + " | ".join(PAPER[alg]) + " |"
            )
    write_table(args, "table1", lines)

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.5))
    for ax, (alg, dirs) in zip(axes, runs.items()):
        draw_trajectory(ax, metrics(dirs[0], args.budget), run_arena(dirs[0]), f"{LABEL[alg]} (seed 0)")
    fig.tight_layout()
    fig.savefig(args.results / f"fig_trajectory{args.tag}.png", dpi=120)
    plt.close(fig)

    curves_figure(runs, ("qd_score", "coverage"), LABEL, args.budget, args.results / f"fig_baselines_performance{args.tag}.png")


if __name__ == "__main__":
    main()
