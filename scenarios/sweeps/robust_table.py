"""The tables of docs/robust-law.md: the paper's law against blf_robust, cell by cell.

    twin sweep scenarios/sweeps/robust_ranging.toml --out logs/sweeps/robust_ranging --workers 1
    twin sweep scenarios/sweeps/robust_mocap.toml --out logs/sweeps/robust_mocap --workers 1
    python scenarios/sweeps/robust_table.py logs/sweeps/robust_ranging logs/sweeps/robust_mocap

One row per grid cell (law, estimator, radio noise): breaches of r_s = 0.4 m with their 95 %
Wilson interval (``twin.sweeps.intervals.wilson``, the sweep report's), the worst and median
closest approach [m], the median |final range - r_d| (mean range over the last 10 s, r_d = 1 m),
the runs that converged onto C_d with their interval and median time, and the median number of
entries into C_a. Then, for a sweep whose cells differ only in the law, the paired difference of
the convergence times on the same starts.
"""

from __future__ import annotations

import csv
import statistics
import sys
from collections import defaultdict
from pathlib import Path

from twin.sweeps.intervals import wilson

CELL_KEYS = ("controller.law", "estimator.kind", "ranging.noise_std_m")
DESIRED_M = 1.0


def _rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "results.csv").open(newline="") as handle:
        return [row for row in csv.DictReader(handle) if row["status"] == "ok"]


def _cells(rows: list[dict[str, str]]) -> dict[tuple[str, ...], list[dict[str, str]]]:
    keys = [key for key in CELL_KEYS if key in rows[0]]
    cells: dict[tuple[str, ...], list[dict[str, str]]] = defaultdict(list)
    for row in rows:
        cells[tuple(row[key] for key in keys)].append(row)
    return dict(sorted(cells.items()))


def _median(values: list[float]) -> str:
    return f"{statistics.median(values):.3f}" if values else "n/a"


def table(rows: list[dict[str, str]]) -> str:
    """The markdown table of one sweep (module docstring)."""
    lines = ["| cell | breached r_s (95 % CI) | closest [m] | median closest [m] | "
             "median abs(final - r_d) [m] | converged (95 % CI) | median converged at [s] | "
             "median entries |", "|" + " --- |" * 8]
    for cell, runs in _cells(rows).items():
        n = len(runs)
        breach = wilson(sum(row["safe"] == "false" for row in runs), n)
        closest = sorted(float(row["min_range_m"]) for row in runs)
        final = [abs(float(row["final_range_m"]) - DESIRED_M) for row in runs]
        times = [float(row["converged_at_s"]) for row in runs if row["converged_at_s"]]
        conv = wilson(len(times), n)
        entries = statistics.median(int(row["aux_entries"]) for row in runs)
        lines.append(f"| {' / '.join(cell)} | {breach.text()} | {closest[0]:.3f} | "
                     f"{_median(closest)} | {_median(final)} | {conv.text()} | "
                     f"{_median(times) if times else 'n/a'} | {entries:g} |")
    return "\n".join(lines)


def paired(rows: list[dict[str, str]]) -> str:
    """blf_robust's convergence time minus the paper law's, on the same starts [s]."""
    by_start: dict[tuple[str, str], dict[str, float]] = defaultdict(dict)
    for row in rows:
        if row["converged_at_s"]:
            start = (row["robot.range_m"], row["robot.bearing_deg"])
            by_start[start][row["controller.law"]] = float(row["converged_at_s"])
    diffs = sorted(t["blf_robust"] - t["blf"] for t in by_start.values() if len(t) == 2)
    if not diffs:
        return "no start converged under both laws"
    return (f"{len(diffs)} starts converged under both laws: blf_robust - blf = median "
            f"{statistics.median(diffs):+.1f} s (range {diffs[0]:+.1f} to {diffs[-1]:+.1f} s); "
            f"blf_robust faster on {sum(d < 0 for d in diffs)} of {len(diffs)}")


def main(argv: list[str]) -> int:
    for folder in map(Path, argv):
        rows = _rows(folder)
        print(f"## {folder.name} ({len(rows)} finished runs)\n\n{table(rows)}\n")
        if all(key not in rows[0] for key in CELL_KEYS[1:]):
            print(paired(rows) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
