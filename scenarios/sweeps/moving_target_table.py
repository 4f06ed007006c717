"""The tables of docs/moving-target.md: the paper's law against a moving target, speed by speed.

    twin sweep scenarios/sweeps/moving_target_straight.toml \
        --out logs/sweeps/moving_target_straight --workers 1
    twin sweep scenarios/sweeps/moving_target_evasive.toml \
        --out logs/sweeps/moving_target_evasive --workers 1
    python scenarios/sweeps/moving_target_table.py logs/sweeps/moving_target_straight \
        logs/sweeps/moving_target_evasive

One row per target speed (``target.speed_mps``, also as a fraction of V): the runs that breached
r_s = 0.4 m (closest approach to the moving H below r_s) with their 95 % Wilson interval
(``twin.sweeps.intervals.wilson``, the sweep report's), the worst and median closest approach [m],
the median final range about the moving H (mean over the last 10 s) [m], the median number of
entries into C_a and of barrier-breach events (eta >= delta: the bounded fallback acted).
"""

from __future__ import annotations

import csv
import statistics
import sys
from pathlib import Path

from twin.sweeps.intervals import wilson

SAFETY_M = 0.4
SPEED_MPS = 0.6
"""The robot's speed V [m/s] of paper_multi_entry (the fraction column divides by it)."""


def _rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "results.csv").open(newline="") as handle:
        return [r for r in csv.DictReader(handle) if r["status"] == "ok"]


def _cell(rows: list[dict[str, str]], speed: float) -> str:
    closest = sorted(float(r["min_range_m"]) for r in rows)
    final = [float(r["final_range_m"]) for r in rows]
    entries = [int(r["aux_entries"]) for r in rows]
    barrier = [int(r["barrier_breaches"]) for r in rows]
    w = wilson(sum(c < SAFETY_M for c in closest), len(rows))
    return (f"| {speed:.2f} | {speed / SPEED_MPS:.2f} | {w.count}/{w.runs} = {100 * w.rate:.0f} % "
            f"({100 * w.low:.0f}-{100 * w.high:.0f} %) | {closest[0]:.3f} | "
            f"{statistics.median(closest):.3f} | {statistics.median(final):.2f} | "
            f"{statistics.median(entries):g} | {statistics.median(barrier):g} |")


def table(folder: Path) -> str:
    """The markdown table of one sweep folder."""
    rows = _rows(folder)
    lines = [f"`{folder.name}` ({len(rows)} finished runs):", "",
             "| target speed [m/s] | fraction of V | breached r_s (rate, 95 % CI) | closest [m] "
             "| median closest [m] | median final range [m] | median C_a entries "
             "| median barrier events |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for speed in sorted({float(r["target.speed_mps"]) for r in rows}):
        lines.append(_cell([r for r in rows if float(r["target.speed_mps"]) == speed], speed))
    return "\n".join(lines)


if __name__ == "__main__":
    print("\n\n".join(table(Path(arg)) for arg in sys.argv[1:]))
