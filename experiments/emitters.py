"""fig:emitter_results (paper section 5.4): objectives in imagination x prioritisation.

Emitters in imagination: Iso+LineDD (objective-agnostic), CMA-ES emitters maximising or
minimising model disagreement, and a random direction in descriptor space; each with the
prioritisations novelty, high disagreement and low disagreement.

    python experiments/emitters.py
    python experiments/emitters.py --budget 300 --seeds 2 --tag _cpu300 model.hidden_sizes=[64,64] model.model_step=10
    python experiments/emitters.py --priorities novelty ...   # one column of the figure: a third of the runs

Writes ``results/emitters{tag}.csv``, ``.md`` and ``emitters{tag}.png`` (per prioritisation:
disagreement of the selected behaviours, archive size over evaluations, recovery steps).
"""

from __future__ import annotations

import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common import CONFIGS, add_subset, arguments, curve, finals, mean_std, median_band, run_grid, write_table  # noqa: E402

EMITTERS = ("iso_line_dd", "cma_max_disagreement", "cma_min_disagreement", "cma_random_direction")
PRIORITIES = ("novelty", "high_disagreement", "low_disagreement")
"""The figure's prioritisations: names of ``selection.priority`` (rfqd_jax/selection/prioritisations.py)."""


def _overrides(emitter: str, priority: str) -> list[str]:
    """The settings of one run of the figure: the emitter in imagination and the prioritisation."""
    return [f"imagination.emitter={emitter}", f"selection.priority={priority}"]


def _moving_mean(values: np.ndarray, valid: np.ndarray, window: int) -> np.ndarray:
    """Mean (T,) of the ``valid`` entries of ``values`` (T,) in a centred window; NaN where there are none.

    Sums and counts are smoothed alike, so the zero padding at both ends does not pull the mean down.
    """
    kernel = np.ones(window)
    total = np.convolve(np.where(valid, values, 0.0), kernel, mode="same")
    count = np.convolve(valid.astype(float), kernel, mode="same")
    return np.where(count > 0, total / np.maximum(count, 1.0), np.nan)


def main() -> None:
    args = arguments(
        __doc__.split("\n\n")[0], default_budget=10_000, extra=lambda parser: add_subset(parser, "--priorities", PRIORITIES, "prioritisation")
    )
    variants = {f"{e}-{p}": _overrides(e, p) for e in EMITTERS for p in args.priorities}
    runs = run_grid(CONFIGS / "emitters.yaml", variants, args)
    fig, axes = plt.subplots(3, len(args.priorities), figsize=(4 * len(args.priorities), 9), squeeze=False)
    lines = [
        "| emitter | prioritisation | archive size | recovery steps | recovery steps per 100 cells | mean selected disagreement |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    with open(args.results / f"emitters{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["emitter", "priority", "seed", "num_filled", "recovery_steps", "mean_disagreement"])
        for j, priority in enumerate(args.priorities):
            for i, emitter in enumerate(EMITTERS):
                dirs = runs[f"{emitter}-{priority}"]
                ev, dis = curve(dirs, "disagreement", args.budget)
                _, size = curve(dirs, "num_filled", args.budget)
                # only steps that executed an imagined candidate carry a (positive) predicted disagreement
                mean_dis = np.array([row[row > 0].mean() if np.any(row > 0) else 0.0 for row in dis])
                rec = finals(dirs, ["recovery_steps"], args.budget)["recovery_steps"]
                cells = size[:, -1]
                # safety per cell gained: an emitter whose archive stops growing is not safer for it
                per_cell = 100.0 * rec / np.maximum(cells, 1.0)
                for s in range(len(dirs)):
                    writer.writerow([emitter, priority, s, cells[s], rec[s], mean_dis[s]])
                lines.append(f"| {emitter} | {priority} | {mean_std(cells)} | {mean_std(rec)} | {mean_std(per_cell)} | {mean_std(mean_dis)} |")
                colour = f"C{i}"
                window = max(1, len(ev) // 50)
                smooth = np.array([_moving_mean(r, r > 0, window) for r in dis])
                median_band(axes[0, j], ev, smooth, label=emitter, colour=colour)
                axes[1, j].plot(ev, np.median(size, axis=0), color=colour)
                axes[2, j].boxplot(rec, positions=[i], widths=0.6)
            axes[0, j].set_title(priority)
            axes[0, j].set_ylabel("disagreement of selected")
            axes[1, j].set_ylabel("archive size")
            axes[1, j].set_xlabel("real evaluations")
            axes[2, j].set_xticks(range(len(EMITTERS)), [e.replace("cma_", "") for e in EMITTERS], rotation=20, fontsize=7)
            axes[2, j].set_ylabel("recovery steps")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.results / f"emitters{args.tag}.png", dpi=110)
    write_table(args, "emitters", lines)


if __name__ == "__main__":
    main()
