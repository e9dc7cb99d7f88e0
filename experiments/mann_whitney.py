"""Two per-seed CSVs of ``policy_comparison.py`` side by side (e.g. one setting on and off), with tests.

    python experiments/mann_whitney.py results/policy_comparison_cpu1000_refill.csv results/policy_comparison_cpu1000_norefill.csv

For each configuration (constraint, prioritisation) both files hold, and pooled over those, every
column's mean ± sample std and median in each file (coverage in %) and the two-sided Mann-Whitney U test's
p-value (scipy's ``mannwhitneyu``; NaN where all values are equal). Columns a file lacks (older
CSVs, see ``policy_comparison.py``) are left out. Prints a markdown table; ``--out`` also writes it.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
from policy_comparison import KEYS, LATER_KEYS, read_tables
from scipy.stats import mannwhitneyu


def per_configuration(path: Path) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """The (seeds,) values of every column of each configuration in one CSV, in the file's order.

    Exits naming the file if it is not such a CSV or its configurations have different numbers of seeds.
    """
    try:
        with path.open(newline="") as fh:
            configs = [(r["constraint"], r["priority"]) for r in csv.DictReader(fh)]
    except (OSError, KeyError) as err:
        raise SystemExit(f"error: {path} is not a per-seed CSV of policy_comparison.py ({type(err).__name__}: {err})") from None
    counts = {c: configs.count(c) for c in configs}
    if len(set(counts.values())) > 1:
        raise SystemExit(f"error: {path}: the configurations have different numbers of seeds ({counts})")
    return read_tables([path], list(counts), next(iter(counts.values()), 0))


def p_value(a: np.ndarray, b: np.ndarray) -> float:
    """The two-sided Mann-Whitney U test's p-value of samples ``a`` and ``b``; NaN where all values are equal."""
    if len(np.unique(np.concatenate([a, b]))) < 2:
        return float("nan")
    return float(mannwhitneyu(a, b, alternative="two-sided").pvalue)


def _cell(values: np.ndarray) -> str:
    """``mean ± sample std (median)``, one digit after the point."""
    return f"{values.mean():.1f} ± {values.std(ddof=1):.1f} ({np.median(values):.1f})"


def compare(a: dict, b: dict) -> list[str]:
    """The markdown table of ``a`` against ``b`` (each from :func:`per_configuration`)."""
    shared = [c for c in a if c in b]
    if not shared:
        raise SystemExit("error: the two files have no configuration in common")
    columns = [k for k in (*KEYS, *LATER_KEYS) if not any(np.isnan(v[c][k]).any() for v in (a, b) for c in shared)]
    lines = ["| configuration | column | first file | second file | p |", "| --- | --- | --- | --- | --- |"]
    groups = [(f"{c}-{p}", [(c, p)]) for c, p in shared] + ([("pooled", shared)] if len(shared) > 1 else [])
    for name, configs in groups:
        for k in columns:
            scale, label = (100, "coverage (%)") if k == "coverage" else (1, k)
            x, y = (scale * np.concatenate([v[c][k] for c in configs]) for v in (a, b))
            lines.append(f"| {name} | {label} | {_cell(x)} | {_cell(y)} | {p_value(x, y):.2g} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("first", type=Path, help="per-seed CSV of policy_comparison.py")
    parser.add_argument("second", type=Path, help="per-seed CSV of policy_comparison.py")
    parser.add_argument("--out", type=Path, help="also write the table to this markdown file")
    args = parser.parse_args()
    text = "\n".join([f"First: {args.first}; second: {args.second}", "", *compare(per_configuration(args.first), per_configuration(args.second))])
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
