"""Sweeps over fleets: the axes (fleet.count, fleet.spacing_deg, robots.<i>.*), the fleet's table
columns, and the touch rates with their Wilson intervals in sweep.json and report.md."""

from __future__ import annotations

import json
import math

import pytest

from twin.api import sweep
from twin.paths import SCENARIOS_DIR
from twin.scenario import load_scenario
from twin.sweeps.fleet_counts import distance_figures, fleet_counts, touch_phase
from twin.sweeps.fleet_rows import (
    FLEET_COLUMNS,
    combine_certificates,
    fleet_fields,
    fleet_row_summary,
    worst_robot,
)
from twin.sweeps.intervals import wilson
from twin.sweeps.runs import summary_fields
from twin.sweeps.spec import check_runs, expand, load_sweep
from twin.sweeps.table import columns_for

TWO = SCENARIOS_DIR / "fleet_two.toml"
THREE = SCENARIOS_DIR / "fleet_three.toml"


def angle_deg(scenario) -> float:
    """The robot's start angle about H [deg] in (-180, 180]."""
    r = scenario.robot
    return math.degrees(math.atan2(r.y_m - scenario.target.y_m, r.x_m - scenario.target.x_m))


def write(tmp_path, name: str, text: str):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_sweep(path)


# --- the axes ---------------------------------------------------------------------------------


def test_count_and_spacing_axes_reach_every_run(tmp_path):
    spec = write(tmp_path, "axes", f'base = "{THREE}"\n[grid]\n"fleet.count" = [2, 3]\n'
                 '"fleet.spacing_deg" = [40.0, 100.0]\n')
    runs = expand(spec)
    assert check_runs(spec, runs).fleet is not None
    counts = []
    for run in runs:
        scenario = load_scenario(run.base, run.override_map())
        names = scenario.fleet.names
        counts.append(len(names))
        angles = [angle_deg(m.scenario) for m in scenario.fleet.members]
        spacing = dict(run.swept)["fleet.spacing_deg"]
        assert angles[1] - angles[0] == pytest.approx(spacing)
    assert counts == [2, 2, 3, 3]
    assert columns_for(spec)[-len(FLEET_COLUMNS):] == FLEET_COLUMNS


def test_per_robot_random_keys_draw_each_robot_its_own_start(tmp_path):
    spec = write(tmp_path, "own", f'base = "{TWO}"\nruns = 4\nseed = 5\n[random]\n'
                 '"robots.0.range_m" = [0.8, 2.0]\n"robots.1.range_m" = [0.8, 2.0]\n'
                 '"robots.1.angle_deg" = [20.0, 340.0]\n')
    runs = expand(spec)
    check_runs(spec, runs)
    seen = set()
    for run in runs:
        swept = dict(run.swept)
        members = load_scenario(run.base, run.override_map()).fleet.members
        assert members[0].scenario.initial_range_m == pytest.approx(swept["robots.0.range_m"])
        assert members[1].scenario.initial_range_m == pytest.approx(swept["robots.1.range_m"])
        drawn = swept["robots.1.angle_deg"]
        assert angle_deg(members[1].scenario) == pytest.approx(drawn - 360.0 * (drawn > 180))
        seen.add(round(swept["robots.0.range_m"] - swept["robots.1.range_m"], 9))
    assert len(seen) == 4  # the two robots' draws are not the same numbers


def test_a_single_robot_sweep_keeps_its_columns(tmp_path):
    spec = write(tmp_path, "one", f'base = "{SCENARIOS_DIR / "paper_single_entry.toml"}"\n'
                 '[grid]\n"controller.kappa" = [0.05]\n')
    assert not set(FLEET_COLUMNS) & set(columns_for(spec))


# --- the fleet's row --------------------------------------------------------------------------


def robot(min_range: float, converged_at: float | None, final: float, entries: int) -> dict:
    return {"min_range_m": min_range, "safe": min_range >= 0.4, "aux_entries": entries,
            "converged": converged_at is not None, "converged_at_s": converged_at,
            "final_range_m": final, "status": "ok", "duration_s": 60.0, "ticks": 3000}


def fleet_summary(touch_at: float | None, mujoco: bool = False) -> dict:
    robots = {"a": robot(0.62, 20.0, 1.001, 1), "b": robot(0.55, 31.5, 1.24, 2),
              "c": robot(0.70, 25.0, 0.999, 0)}
    return {"scenario": "f", "status": "ok", "error": None, "duration_s": 60.0,
            "min_range_m": 0.55, "safe": True, "safety_breaches": 0, "robot_count": 3,
            "fleet": {"min_robot_distance_m": 0.131 if touch_at else 0.9,
                      "closest_pair": ["a", "b"], "closest_time_s": 12.0,
                      "touched": touch_at is not None, "contact_time_s": touch_at,
                      "mujoco_contact_pairs": [["a", "b"]] if mujoco else [],
                      "mujoco_contact_time_s": touch_at if mujoco else None},
            "robots": robots, "expectations": []}


def test_a_fleet_row_has_the_fleet_columns_and_the_worst_robots_own():
    summary = fleet_summary(12.0, mujoco=True)
    assert worst_robot(summary) == "b"
    row = summary_fields(summary)
    assert row["robot_count"] == 3 and row["touched"] is True and row["mujoco_contact"] is True
    assert row["min_robot_distance_m"] == 0.131 and row["closest_pair"] == ["a", "b"]
    assert row["fleet_converged_at_s"] == 31.5 and row["all_converged"] is True
    assert (row["final_range_min_m"], row["final_range_max_m"]) == (0.999, 1.24)
    assert row["aux_entries"] == 2 and row["min_range_m"] == 0.55  # the worst robot's: b
    assert row["status"] == "ok" and row["safe"] is True
    one_late = fleet_summary(None)
    one_late["robots"]["c"]["converged_at_s"] = None
    one_late["robots"]["c"]["converged"] = False
    assert fleet_fields(one_late)["fleet_converged_at_s"] is None
    assert fleet_row_summary(one_late)["final_range_m"] == 1.24


def test_a_fleet_is_certified_only_when_every_robot_is():
    ok = {"certified": True, "certificate_reasons": [], "in_theta": True, "eta0": 0.2,
          "guaranteed_min_range_m": 0.6, "kappa_threshold": 0.04, "kappa_ratio": 1.2,
          "single_entry_proven": False}
    out = {**ok, "certified": False, "certificate_reasons": ["outside Theta"],
           "in_theta": False, "eta0": 0.6, "guaranteed_min_range_m": None}
    both = combine_certificates({"a": ok, "b": ok})
    assert both["certified"] is True and both["in_theta"] is True
    mixed = combine_certificates({"a": ok, "b": out})
    assert mixed["certified"] is False and mixed["in_theta"] is False
    assert mixed["certificate_reasons"] == ["b: outside Theta"]
    assert mixed["eta0"] == 0.6 and mixed["guaranteed_min_range_m"] is None


# --- the counts -------------------------------------------------------------------------------


def rows_of(*touches):
    out = []
    for i, at in enumerate(touches):
        row = summary_fields(fleet_summary(at))
        row["run"] = i
        out.append(row)
    return out


def test_touch_rates_carry_their_counts_and_wilson_intervals():
    rows = rows_of(12.0, None, 40.0, None, None)  # touched in the transient, on the circle
    assert [touch_phase(r) for r in rows] == ["transient", None, "circle", None, None]
    block = fleet_counts(rows, {"all runs": rows})
    every = block["all"]
    assert every["touched"] == wilson(2, 5).as_dict()
    assert every["touched"]["ci95"][0] > 0.05 and every["touched"]["ci95"][1] < 0.9
    assert (every["touched_in_transient"], every["touched_on_circle"]) == (1, 1)
    assert every["mujoco_contact"]["count"] == 0
    d = distance_figures(rows)
    assert d["min_m"] == 0.131 and d["median_m"] == 0.9
    assert d["p5_m"] == 0.131  # sorted 0.131, 0.131, 0.9, 0.9, 0.9: position 0.2, linear
    spread = distance_figures([{"min_robot_distance_m": v} for v in (0.1, 0.2, 0.3, 0.4, 0.5)])
    assert spread["p5_m"] == pytest.approx(0.12) and spread["median_m"] == 0.3
    failed = {**rows[0], "status": "failed", "run": 9}
    assert fleet_counts([*rows, failed], {"g": rows})["all"]["finished"] == 5
    assert fleet_counts([{"run": 0, "status": "ok"}], {}) is None


def test_a_short_fleet_sweep_writes_the_fleet_rates(tmp_path):
    """Real runs: two 3 s fleets of two and of three robots (generator form)."""
    path = tmp_path / "short.toml"
    path.write_text(f'base = "{THREE}"\nseed = 2\n[set]\nduration_s = 3.0\n'
                    '[grid]\n"fleet.count" = [2, 3]\n')
    sweep(path, out=tmp_path / "out", workers=1, progress=False)
    summary = json.loads((tmp_path / "out" / "sweep.json").read_text())
    block = summary["fleet"]
    assert block["all"]["finished"] == 2 and block["all"]["robot_count"] == [2, 3]
    assert block["all"]["touched"]["interval"] == "Wilson score, 95 %"
    assert [g["group"] for g in block["groups"]] == ["fleet.count = 2", "fleet.count = 3"]
    assert math.isfinite(block["all"]["min_robot_distance"]["median_m"])
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Robots and each other" in report and "0/2 = 0 % (95 % CI 0-66 %)" in report
    header = (tmp_path / "out" / "results.csv").read_text().splitlines()[0].split(",")
    assert header[-len(FLEET_COLUMNS):] == list(FLEET_COLUMNS)
    assert "Two robots touched in 0/2" in summary["finding"]
