"""Figures of a run: archive heatmap, trajectory in the arena (paper Fig. 3 style), curves."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rfqd_jax import arenas  # noqa: E402
from rfqd_jax.qd.repertoire import Repertoire  # noqa: E402


def archive_heatmap(repertoire: Repertoire, path: str | Path, title: str = "archive") -> None:
    """Fitness of every filled cell over the descriptor space (grid: image, CVT: scatter)."""
    fit = np.asarray(repertoire.fitnesses)
    fig, ax = plt.subplots(figsize=(5, 4.5))
    lo, hi = repertoire.lower, repertoire.upper
    if repertoire.kind == "grid":
        image = np.where(np.isfinite(fit), fit, np.nan).reshape(repertoire.resolution).T
        im = ax.imshow(image, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), vmin=-np.pi, vmax=0, cmap="viridis")
    else:
        filled = np.isfinite(fit)
        cent = np.asarray(repertoire.centroids)[filled]
        im = ax.scatter(cent[:, 0], cent[:, 1], c=fit[filled], vmin=-np.pi, vmax=0, s=6, cmap="viridis")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    fig.colorbar(im, ax=ax, label="fitness")
    ax.set_xlabel("x displacement (m)")
    ax.set_ylabel("y displacement (m)")
    ax.set_title(f"{title}: {int(np.isfinite(fit).sum())} cells")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_trajectory(ax: plt.Axes, rows: Sequence[dict[str, Any]], arena: arenas.Arena, title: str = "") -> None:
    """Draw the robot's behaviours (start to end position, coloured by mode) over the arena.

    The safe region is green, the unsafe set red; resets are black crosses.
    """
    half = float(arena.half_extent)
    extent = half + 1.5
    grid = np.linspace(-extent, extent, 300)
    xx, yy = np.meshgrid(grid, grid)
    dist = np.asarray(arenas.signed_distance(arena, np.stack([xx, yy], -1).astype(np.float32)))
    ax.contourf(xx, yy, dist > 0, levels=[-0.5, 0.5, 1.5], colors=["#f4c7c3", "#cdebc5"])
    ax.contour(xx, yy, dist, levels=[0.0], colors="k", linewidths=0.8)
    for mode, colour in (("random", "0.5"), ("variation", "tab:purple"), ("candidate", "tab:orange"), ("recovery", "tab:blue"), ("escape", "tab:red")):
        seg = [r for r in rows if r["mode"] == mode]
        if seg:
            ax.plot([[r["start_x"] for r in seg], [r["x"] for r in seg]], [[r["start_y"] for r in seg], [r["y"] for r in seg]], color=colour, lw=0.8)
            ax.plot([], [], color=colour, label=mode)
    resets = [r for r in rows if r["reset"]]
    if resets:
        ax.scatter([r["x"] for r in resets], [r["y"] for r in resets], marker="x", color="k", label="reset", zorder=3)
    ax.set_aspect("equal")
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title)


def trajectory(rows: Sequence[dict[str, Any]], arena: arenas.Arena, path: str | Path, title: str = "trajectory") -> None:
    """:func:`draw_trajectory` of one run, saved to ``path`` (paper Fig. 3 style)."""
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_trajectory(ax, rows, arena, title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def curves(rows: Sequence[dict[str, Any]], path: str | Path) -> None:
    """QD-score, coverage and the safety counters over real evaluations."""
    ev = np.array([r["evaluation"] for r in rows])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
    axes[0].plot(ev, [r["qd_score"] for r in rows])
    axes[0].set_ylabel("QD-score")
    axes[1].plot(ev, [100 * r["coverage"] for r in rows])
    axes[1].set_ylabel("coverage (%)")
    counters = ("steps_outside", "resets", "recovery_steps", "collisions", "fallbacks", "falls")
    for key in [k for k in counters if all(k in r for r in rows)]:  # a log older than a counter lacks it
        axes[2].plot(ev, [r[key] for r in rows], label=key)
    axes[2].legend(fontsize=7)
    axes[2].set_ylabel("count")
    for ax in axes:
        ax.set_xlabel("real evaluations")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
