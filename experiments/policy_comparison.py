"""fig:policy_comparison (paper section 5.2): final coverage against recovery steps.

    python experiments/policy_comparison.py                 # 25 variants x 10 seeds x 10,000 evaluations
    python experiments/policy_comparison.py --budget 300 --seeds 2 --tag _cpu300 model.hidden_sizes=[64,64] model.model_step=10
    python experiments/policy_comparison.py --priorities novelty ...   # the paper's main comparison: 5 of the 25 variants
    python experiments/policy_comparison.py --constraints gradient_contextual ...   # one constraint under every prioritisation
    python experiments/policy_comparison.py --from-csv results/a.csv results/b.csv --tag _all   # parts run apart, as one

Writes ``results/policy_comparison{tag}.csv``, ``.md`` and ``.png``. The tables count fallbacks too:
the evaluations at which no candidate passed the constraint (what ``selection.fallback`` then ran),
how many steps outside the safe region were such fallback selections, the refills of the candidate
buffer (and those made at a fallback, ``selection.refill_on_fallback``) and the final QD-score.
``--from-csv`` runs nothing: it makes the table and figure from the per-seed rows of earlier CSVs
(parts of the grid run apart, whose run directories are gone); each chosen
configuration needs seeds 0..N-1 (``--seeds N``) among them, and a seed two files give must agree
on the columns both have. CSVs written before the later columns existed lack them: their cells
read ``n/a`` unless another file gives that seed's.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import numpy as np  # noqa: E402
from common import CONFIGS, add_subset, arguments, exits_after_fallback, finals, mean_std, run_grid, write_table  # noqa: E402

CONSTRAINTS = ("minimal", "contextual", "gradient_minimal", "gradient_contextual", "soft")
PRIORITIES = ("novelty", "high_disagreement", "low_disagreement", "safety", "safety_low_disagreement")
"""The figure's prioritisations: names of ``selection.priority`` (rfqd_jax/selection/prioritisations.py)."""
KEYS = ("coverage", "recovery_steps", "steps_outside", "fallbacks")
"""The per-seed values of each configuration at the budget that every CSV of this script holds."""
LATER_KEYS = ("exits_after_fallback", "refills", "fallback_refills", "qd_score")
"""The per-seed values the CSV holds after ``KEYS``; CSVs written before these were added lack them."""


def _subsets(parser: argparse.ArgumentParser) -> None:
    """The script's own flags: ``--constraints`` and ``--priorities`` pick a part of the grid."""
    add_subset(parser, "--constraints", CONSTRAINTS, "constraint")
    add_subset(parser, "--priorities", PRIORITIES, "prioritisation")
    parser.add_argument(
        "--from-csv", type=Path, nargs="+", metavar="CSV",
        help="run nothing: the table and figure from these earlier per-seed CSVs of this script",
    )


def main() -> None:
    args = arguments(__doc__.split("\n\n")[0], default_budget=10_000, extra=_subsets)
    chosen = [(c, p) for c in args.constraints for p in args.priorities]  # in the flags' order
    if args.from_csv:
        values = read_tables(args.from_csv, chosen, args.seeds)
        args.results.mkdir(parents=True, exist_ok=True)
    else:
        variants = {f"{c}-{p}": _overrides(c, p) for c, p in chosen}
        runs = run_grid(CONFIGS / "policy_comparison.yaml", variants, args)
        values = {(c, p): _values(runs[f"{c}-{p}"], args.budget) for c, p in chosen}
    write_results(args, values)


def _values(runs: list[Path], budget: int) -> dict[str, np.ndarray]:
    """The (seeds,) value of every key of ``KEYS`` and ``LATER_KEYS`` in ``runs`` at evaluation ``budget``."""
    values = finals(runs, [k for k in (*KEYS, *LATER_KEYS) if k != "exits_after_fallback"], budget)
    values["exits_after_fallback"] = np.array([exits_after_fallback(r, budget) for r in runs], dtype=float)
    return values


def _overrides(constraint: str, priority: str) -> list[str]:
    """The selection settings of one configuration of the grid."""
    return [f"selection.constraint={constraint}", f"selection.priority={priority}"]


def read_tables(paths: list[Path], chosen: list[tuple[str, str]], seeds: int) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """The (seeds,) values of every key of each ``chosen`` (constraint, prioritisation) from earlier CSVs.

    A ``LATER_KEYS`` value no file gives is NaN. Exits naming the file that cannot be read as such
    a CSV, the files and row where two files disagree on a seed, or the configuration whose seeds
    0..seeds-1 are not all there.
    """
    found: dict[tuple[str, str, int], tuple[dict[str, float], Path]] = {}
    for path in paths:
        try:
            with path.open(newline="") as fh:
                rows = [((r["constraint"], r["priority"], int(r["seed"])), _row_values(r)) for r in csv.DictReader(fh)]
        except (OSError, KeyError, TypeError, ValueError) as err:
            raise SystemExit(f"error: {path} is not a per-seed CSV of this script ({type(err).__name__}: {err})") from None
        for where, value in rows:
            known, first = found.get(where, ({}, path))
            if any(known[k] != v for k, v in value.items() if k in known):
                raise SystemExit(f"error: {path} and {first} disagree on {'/'.join(map(str, where))}")
            found[where] = ({**value, **known}, first)
    values = {}
    for c, p in chosen:
        missing = [s for s in range(seeds) if (c, p, s) not in found]
        if missing:
            raise SystemExit(f"error: no row of {c}-{p} seed {', '.join(map(str, missing))} in {', '.join(map(str, paths))}")
        rows = [found[(c, p, s)][0] for s in range(seeds)]
        values[(c, p)] = {k: np.array([row.get(k, np.nan) for row in rows]) for k in (*KEYS, *LATER_KEYS)}
    return values


def _row_values(row: dict[str, str]) -> dict[str, float]:
    """The values of one CSV row: every one of ``KEYS`` (KeyError if one is missing), those of ``LATER_KEYS`` it has."""
    return {k: float(row[k]) for k in KEYS} | {k: float(row[k]) for k in LATER_KEYS if k in row}


def write_results(args: argparse.Namespace, values: dict[tuple[str, str], dict[str, np.ndarray]]) -> None:
    """The per-seed CSV, the table (mean ± std) and the figure of ``values``, in its order."""
    lines = [
        "| constraint | prioritisation | final coverage (%) | recovery steps | steps outside | of them after a fallback "
        "| fallbacks | refills | of them at a fallback | QD-score |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    fig, ax = plt.subplots(figsize=(7, 5))
    markers = dict(zip(PRIORITIES, "os^vD"))  # one marker per prioritisation in every figure
    with open(args.results / f"policy_comparison{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["constraint", "priority", "seed", *KEYS, *LATER_KEYS])
        for (constraint, priority), per_key in values.items():
            cov, rec = per_key["coverage"], per_key["recovery_steps"]
            for s in range(len(cov)):
                writer.writerow([constraint, priority, s, *(per_key[k][s] for k in (*KEYS, *LATER_KEYS))])
            cells = [mean_std(per_key[k]) for k in ("recovery_steps", "steps_outside", "exits_after_fallback", "fallbacks", *LATER_KEYS[1:])]
            lines.append(f"| {constraint} | {priority} | {mean_std(100 * cov)} | {' | '.join(cells)} |")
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
