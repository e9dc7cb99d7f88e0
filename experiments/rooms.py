"""fig:environments and fig:advanced_qd_scores (paper section 5.3): rooms with 0-15 columns.

RF-QD (minimal constraint, safety + low disagreement) against DA-QD reset on any collision
and naive DA-QD (never reset).

    python experiments/rooms.py
    python experiments/rooms.py --budget 300 --seeds 2 --tag _cpu300 model.hidden_sizes=[64,64] model.model_step=10
    python experiments/rooms.py --columns 0,15 --algorithms rf_qd,da_qd ...   # a part of the figure's points

Writes ``results/rooms{tag}.csv``, ``.md``, ``rooms_qd_scores{tag}.png`` (QD-score against the
number of obstacles) and ``rooms_examples{tag}.png`` (seed-0 trajectories and archives).
"""

from __future__ import annotations

import argparse
import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common import CONFIGS, add_subset, arguments, finals, logged, mean_std, metrics, run_arena, run_grid, write_table  # noqa: E402

from rfqd_jax.plots import draw_trajectory  # noqa: E402

COLUMNS = (0, 5, 10, 15)
ALGORITHMS = {"rf_qd": "RF-QD", "da_qd": "DA-QD (collision resets)", "naive_da_qd": "naive DA-QD"}


def main() -> None:
    def subsets(parser: argparse.ArgumentParser) -> None:
        add_subset(parser, "--algorithms", ALGORITHMS, "algorithm")
        add_subset(parser, "--columns", [str(n) for n in COLUMNS], "number of columns")

    args = arguments(__doc__.split("\n\n")[0], default_budget=10_000, extra=subsets)
    algorithms = {alg: ALGORITHMS[alg] for alg in args.algorithms}
    columns = sorted(int(n) for n in args.columns)
    variants = {f"{alg}-{n}": [f"loop.algorithm={alg}", f"arena.num_columns={n}"] for alg in algorithms for n in columns}
    runs = run_grid(CONFIGS / "rooms.yaml", variants, args)
    lines = ["| algorithm | columns | QD-score | coverage (%) | collisions | resets |", "| --- | --- | --- | --- | --- | --- |"]
    fig, ax = plt.subplots(figsize=(6, 4))
    with open(args.results / f"rooms{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["algorithm", "columns", "seed", "qd_score", "coverage", "collisions", "resets"])
        for alg, label in algorithms.items():
            means, stds = [], []
            for n in columns:
                dirs = runs[f"{alg}-{n}"]
                qd, cov, col, res = finals(dirs, ("qd_score", "coverage", "collisions", "resets"), args.budget).values()
                for s in range(len(dirs)):
                    writer.writerow([alg, n, s, qd[s], cov[s], col[s], res[s]])
                lines.append(f"| {label} | {n} | {mean_std(qd)} | {mean_std(100 * cov)} | {mean_std(col)} | {mean_std(res)} |")
                means.append(qd.mean())
                stds.append(qd.std())
            means, stds = np.array(means), np.array(stds)
            ax.plot(columns, means, marker="o", label=label)
            ax.fill_between(columns, means - stds, means + stds, alpha=0.2)
    ax.set_xlabel("number of obstacles (columns in the room)")
    ax.set_ylabel("QD-score (rad: sum of fitness + π over cells)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.results / f"rooms_qd_scores{args.tag}.png", dpi=120)
    plt.close(fig)
    write_table(args, "rooms", lines)

    if "rf_qd" not in algorithms:
        return  # the examples are RF-QD's path and archive beside DA-QD's
    shown = [alg for alg in ("rf_qd", "da_qd") if alg in algorithms]
    fig, axes = plt.subplots(1 + len(shown), len(columns), figsize=(3.6 * len(columns) + 1, 3.4 * (1 + len(shown))), squeeze=False)
    for j, n in enumerate(columns):
        rf_dir = runs[f"rf_qd-{n}"][0]
        draw_trajectory(axes[0, j], metrics(rf_dir, args.budget), run_arena(rf_dir), f"{n} columns: RF-QD path")
        axes[0, j].set_xlabel("x (m)")
        axes[0, j].set_ylabel("y (m)")
        for i, alg in enumerate(shown, start=1):
            archive = np.load(runs[f"{alg}-{n}"][0] / "archive.npz")
            filled = np.isfinite(archive["fitnesses"])
            cells = axes[i, j].scatter(*archive["descriptors"][filled].T, c=archive["fitnesses"][filled], s=4, vmin=-np.pi, vmax=0)
            axes[i, j].set_xlim(-1.5, 1.5)
            axes[i, j].set_ylim(-1.5, 1.5)
            axes[i, j].set_aspect("equal")
            axes[i, j].set_xlabel("descriptor: end x (m)", fontsize=8)
            axes[i, j].set_ylabel("descriptor: end y (m)", fontsize=8)
            # archive.npz is the run's last; a run reused from a larger budget has gone further
            end = logged(runs[f"{alg}-{n}"][0])
            axes[i, j].set_title(f"{ALGORITHMS[alg]} archive" + (f" (evaluation {end})" if end != args.budget else ""), fontsize=9)
    fig.tight_layout()
    fig.colorbar(cells, ax=axes[1:, :].ravel().tolist(), shrink=0.6, label="fitness (rad)")
    fig.savefig(args.results / f"rooms_examples{args.tag}.png", dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
