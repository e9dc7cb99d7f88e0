"""Figures of a run: archive heatmap, trajectory in the arena (paper Fig. 3 style), curves."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from rfqd_jax import arenas  # noqa: E402
from rfqd_jax.qd.repertoire import Repertoire  # noqa: E402
from rfqd_jax.torso_path import row_path  # noqa: E402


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


MODE_COLOURS = (("random", "0.5"), ("variation", "tab:purple"), ("candidate", "tab:orange"), ("recovery", "tab:blue"), ("escape", "tab:red"))
"""The colour of each behaviour mode in :func:`draw_trajectory`, in legend order."""


def draw_trajectory(ax: plt.Axes, rows: Sequence[dict[str, Any]], arena: arenas.Arena, title: str = "") -> None:
    """Draw the torso's way through the arena, one line per behaviour coloured by its mode.

    Each behaviour is drawn through the torso positions its row stores (``path``); rows from
    before that column draw the straight segment from their start to their end. The safe region
    is green, the unsafe set red; the run's first start is a white circle, its last end a black
    star, resets are black crosses.
    """
    half = float(arena.half_extent)
    extent = half + 1.5
    grid = np.linspace(-extent, extent, 300)
    xx, yy = np.meshgrid(grid, grid)
    dist = np.asarray(arenas.signed_distance(arena, np.stack([xx, yy], -1).astype(np.float32)))
    ax.contourf(xx, yy, dist > 0, levels=[-0.5, 0.5, 1.5], colors=["#f4c7c3", "#cdebc5"])
    ax.contour(xx, yy, dist, levels=[0.0], colors="k", linewidths=0.8)
    for mode, colour in MODE_COLOURS:
        paths = [row_path(r) for r in rows if r["mode"] == mode]
        if paths:
            ax.add_collection(LineCollection(paths, colors=colour, linewidths=0.8, label=mode))
    resets = [r for r in rows if r["reset"]]
    if resets:
        ax.scatter([r["x"] for r in resets], [r["y"] for r in resets], marker="x", color="k", label="reset", zorder=3)
    if rows:
        first, last = row_path(rows[0])[0], row_path(rows[-1])[-1]
        ax.plot(*first, "o", ms=6, mfc="white", mec="k", zorder=4, label="start")
        ax.plot(*last, "*", ms=11, mfc="k", mec="white", zorder=4, label="end")
    ax.set_aspect("equal")
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    ax.set_title(title)


def trajectory(rows: Sequence[dict[str, Any]], arena: arenas.Arena, path: str | Path, title: str = "trajectory") -> None:
    """:func:`draw_trajectory` of one run, saved to ``path`` (paper Fig. 3 style)."""
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_trajectory(ax, rows, arena, title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


COUNTER_PANELS = (
    ("safety events", (("steps_outside", "tab:red", "-", "o"), ("resets", "k", "--", "x"), ("collisions", "tab:orange", "-.", "s"), ("falls", "tab:purple", ":", "^"))),
    ("recovery moves and fallback selections", (("recovery_steps", "tab:blue", "-", "o"), ("fallbacks", "tab:green", "--", "d"))),
)
"""The cumulative counters of :func:`curves`, by panel title: (key, colour, line style, marker).
Steps outside and recovery steps are often equal (each step outside is recovered from in one
move), so they get panels of their own; within a panel the styles and staggered markers keep
equal lines apart."""


def draw_curves(rows: Sequence[dict[str, Any]]) -> plt.Figure:
    """A figure of QD-score, coverage and the cumulative safety and recovery counters
    (:data:`COUNTER_PANELS`) of one run's rows over real evaluations (2 x 2 panels).

    A counter that the rows lack (a log from before it) is left out of its panel.
    """
    ev = np.array([r["evaluation"] for r in rows])
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    axes[0, 0].plot(ev, [r["qd_score"] for r in rows])
    axes[0, 0].set_ylabel("QD-score (sum of fitness + π)")
    axes[0, 1].plot(ev, [100 * r["coverage"] for r in rows])
    axes[0, 1].set_ylabel("coverage (% of cells)")
    for ax, (name, counters) in zip(axes[1], COUNTER_PANELS):
        present = [c for c in counters if rows and all(c[0] in r for r in rows)]
        for i, (key, colour, style, marker) in enumerate(present):
            ax.plot(
                ev, [r[key] for r in rows], color=colour, ls=style, lw=1.4, marker=marker, ms=5, mfc="none",
                markevery=(0.03 + 0.05 * i, 0.2), label=key.replace("_", " "),
            )
        ax.set_title(name, fontsize=10)
        ax.set_ylabel("cumulative count")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        if present:
            ax.legend(fontsize=8, loc="upper left")
    for ax in axes.flat:
        ax.set_xlabel("real evaluations")
    fig.tight_layout()
    return fig


def curves(rows: Sequence[dict[str, Any]], path: str | Path) -> None:
    """:func:`draw_curves` of one run, saved to ``path``."""
    fig = draw_curves(rows)
    fig.savefig(path, dpi=120)
    plt.close(fig)
