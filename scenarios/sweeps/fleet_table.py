"""The tables of docs/fleet-finding.md: robots on the paper's law and on "blf_spaced", same starts.

    for n in paper_two paper_three spaced_two spaced_three spaced_blind_two; do
        twin sweep scenarios/sweeps/fleet_$n.toml --out logs/sweeps/fleet_$n --workers 1
    done
    cd logs/sweeps && python ../../scenarios/sweeps/fleet_table.py fleet_paper_two \
        fleet_spaced_two fleet_spaced_blind_two fleet_paper_three fleet_spaced_three

One row per sweep folder, over its finished runs (status ok): touched (two centres within 0.14 m
or a MuJoCo contact between two robots) and MuJoCo contact alone, each with its 95 % Wilson
interval (``twin.sweeps.intervals.wilson``, the sweep report's); the touches before and after the
last robot settled onto C_d (``fleet_converged_at_s``); r_s breaches; the smallest robot-to-robot
distance (median, 5th percentile by numpy's linear interpolation, smallest) [m]; the price: the
median and largest time for every robot to settle [s], the runs where some robot had not
settled, and the largest final range spread (largest minus smallest robot final range, each the
mean over the last 10 s) [m]. Then, for each pair of folders with the same runs (the same sweep
seed and draws), the runs that touched in one and not in the other, and whether two folders'
rows are the same numbers (the ablation).

    python scenarios/sweeps/fleet_table.py contacts scenarios/sweeps/fleet_paper_two.toml 34 49
    python scenarios/sweeps/fleet_table.py contacts scenarios/sweeps/fleet_paper_two.toml \
        logs/sweeps/fleet_paper_two

runs those runs of a sweep again (the given indices, or every run that touched in a results
folder; in memory, the same scenario and seed: the same numbers) and prints, per run, each
robot's settling time, final range and entries into C_a, the first touch, and how long two
centres were within 0.15 m (MoCap capture instants x their period, 10 ms), then the median and
largest of those times.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from twin.sweeps.intervals import wilson

CLOSE_M = 0.15
"""Centre distance counted as in contact by ``contacts`` [m]: side by side the tyres touch at
0.147 m (docs/fleet.md)."""
SAME_COLUMNS = ("min_range_m", "min_robot_distance_m", "touched", "contact_time_s",
                "fleet_converged_at_s", "final_range_min_m", "final_range_max_m")
"""The columns compared to call two folders' rows the same numbers."""


def rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "results.csv").open(newline="") as handle:
        return [r for r in csv.DictReader(handle) if r["status"] == "ok"]


def number(text: str) -> float | None:
    return float(text) if text not in ("", None) else None


def phase(row: dict[str, str]) -> str | None:
    if row["touched"] != "true":
        return None
    at, settled = number(row["contact_time_s"]), number(row["fleet_converged_at_s"])
    return "circle" if at is not None and settled is not None and at >= settled else "transient"


def line(folder: Path, table: list[dict[str, str]]) -> str:
    n = len(table)
    touched = sum(r["touched"] == "true" for r in table)
    mujoco = sum(r["mujoco_contact"] == "true" for r in table)
    breached = sum(r["safe"] == "false" for r in table)
    phases = [phase(r) for r in table]
    d = np.array([float(r["min_robot_distance_m"]) for r in table])
    settle = [number(r["fleet_converged_at_s"]) for r in table]
    settled = [s for s in settle if s is not None]
    spread = [float(r["final_range_max_m"]) - float(r["final_range_min_m"]) for r in table]
    return (f"| {folder.name} | {table[0]['robot_count']} | {n} | {wilson(touched, n).text()} | "
            f"{phases.count('transient')} / {phases.count('circle')} | "
            f"{wilson(mujoco, n).text()} | {wilson(breached, n).text()} | "
            f"{np.median(d):.3f} / {np.percentile(d, 5):.3f} / {d.min():.3f} | "
            f"{np.median(settled):.1f} / {max(settled):.1f} ({n - len(settled)} not settled) | "
            f"{max(spread):.3f} |")


def compare(a: Path, ta: list[dict[str, str]], b: Path, tb: list[dict[str, str]]) -> str:
    by_run = {r["run"]: r for r in tb}
    common = [r for r in ta if r["run"] in by_run and r["seed"] == by_run[r["run"]]["seed"]]
    only_a = [r["run"] for r in common if r["touched"] == "true"
              and by_run[r["run"]]["touched"] != "true"]
    only_b = [r["run"] for r in common if r["touched"] != "true"
              and by_run[r["run"]]["touched"] == "true"]
    same = all(r[c] == by_run[r["run"]][c] for r in common for c in SAME_COLUMNS)
    return (f"- {a.name} vs {b.name}: {len(common)} common runs; touched only in {a.name}: "
            f"{len(only_a)} {only_a}; only in {b.name}: {len(only_b)} {only_b}; "
            f"same numbers ({', '.join(SAME_COLUMNS)}): {same}")


def contacts(sweep_file: str, picks: list[str]) -> None:
    """Re-run runs of a sweep in memory and print their contact spans (module docstring); picks:
    run indices, or one results folder (then every run that touched in it)."""
    from twin.scenario import load_scenario
    from twin.sim.fleet import run_fleet
    from twin.sweeps.spec import expand, load_sweep

    runs = expand(load_sweep(sweep_file))
    if len(picks) == 1 and Path(picks[0]).is_dir():
        indices = [int(r["run"]) for r in rows(Path(picks[0])) if r["touched"] == "true"]
    else:
        indices = [int(i) for i in picks]
    spans = []
    for index in indices:
        run = runs[index]
        result = run_fleet(load_scenario(run.base, run.override_map()))
        s, t, d = result.summary, result.pairs["t_s"], result.pairs["min_distance_m"]
        step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        close = t[d < CLOSE_M]
        spans.append(close.size * step)
        robots = {n: (x["converged_at_s"], round(x["final_range_m"], 3), x["aux_entries"])
                  for n, x in s["robots"].items()}
        span = f"{close.min():.2f}-{close.max():.2f} s, {close.size * step:.2f} s in all" \
            if close.size else "never"
        print(f"run {index}: robots (settled at [s], final range [m], entries) {robots}; first "
              f"touch {s['fleet']['contact_time_s']} s; within {CLOSE_M} m: {span}; distance at "
              f"the end {d[-1]:.3f} m")
    if spans:
        print(f"time within {CLOSE_M} m over these {len(spans)} runs [s]: median "
              f"{np.median(spans):.2f}, largest {max(spans):.2f}, runs over 5 s: "
              f"{sum(x > 5.0 for x in spans)}")


def main(folders: list[str]) -> None:
    paths = [Path(f) for f in folders]
    tables = {p: rows(p) for p in paths}
    print("| sweep | robots | runs | touched (95 % CI) | transient / circle | MuJoCo contact | "
          "breached r_s | min robot distance median / 5th pct / smallest [m] | all settled: "
          "median / largest [s] | largest final range spread [m] |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for p in paths:
        print(line(p, tables[p]))
    print()
    for i, a in enumerate(paths):
        for b in paths[i + 1:]:
            if tables[a][0]["robot_count"] == tables[b][0]["robot_count"]:
                print(compare(a, tables[a], b, tables[b]))


if __name__ == "__main__":
    if sys.argv[1:2] == ["contacts"]:
        contacts(sys.argv[2], sys.argv[3:])
    else:
        main(sys.argv[1:])
