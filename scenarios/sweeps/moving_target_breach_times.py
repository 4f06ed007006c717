"""When the breaches of a moving-target sweep happen: every breached run re-run from its row.

    python scenarios/sweeps/moving_target_breach_times.py logs/sweeps/moving_target_straight

Each run whose closest approach in ``results.csv`` is below r_s = 0.4 m is run again from the
sweep's ``[set]`` and the row's sampled keys and seed (the reproduce command of the report); its
closest approach must equal the table's (determinism, checked to 1e-9 m), and the time of its
first ``safety_breach`` event [s] is collected. Prints, per target speed, how many breached and
the earliest, latest and median first-breach time.
"""

from __future__ import annotations

import csv
import statistics
import sys
from pathlib import Path

import tomllib

from twin.scenario import load_scenario
from twin.sim.loop import run_scenario

SAFETY_M = 0.4
SAMPLED = ("target.speed_mps", "robot.range_m", "robot.bearing_deg", "target.heading_deg")
BASE = Path(__file__).resolve().parent.parent / "paper_multi_entry.toml"


def first_breaches(folder: Path) -> dict[float, list[float]]:
    """{target speed [m/s]: first-breach times [s] of its breached runs}."""
    spec = tomllib.loads((folder / "sweep.toml").read_text(encoding="utf-8"))
    with (folder / "results.csv").open(newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if r["status"] == "ok"]
    out: dict[float, list[float]] = {}
    for row in rows:
        if float(row["min_range_m"]) >= SAFETY_M:
            continue
        overrides = {**spec["set"], **{k: float(row[k]) for k in SAMPLED}, "seed": int(row["seed"])}
        result = run_scenario(load_scenario(BASE, overrides))
        again, table = result.summary["min_range_m"], float(row["min_range_m"])
        if abs(again - table) > 1e-9:
            raise SystemExit(f"run {row['run']}: closest approach {again} m, table {table} m")
        t = min(e.t_s for e in result.trace.events if e.kind == "safety_breach")
        out.setdefault(float(row["target.speed_mps"]), []).append(t)
    return out


if __name__ == "__main__":
    for name in sys.argv[1:]:
        for speed, times in sorted(first_breaches(Path(name)).items()):
            print(f"{Path(name).name} speed {speed} m/s: {len(times)} breached, first breach at "
                  f"t = {min(times):.1f}-{max(times):.1f} s, "
                  f"median {statistics.median(times):.1f} s")
