"""sweep.json counts against the table, the finding, reproduce commands and the report files."""

from __future__ import annotations

import json
import shlex

import pytest

from twin.control.certificate import certify
from twin.paths import DEFAULT_SCENARIO
from twin.scenario import load_scenario, parse_overrides, scenario_to_dict
from twin.sweeps.execute import certificate_fields
from twin.sweeps.intervals import wilson
from twin.sweeps.report import (
    exit_status,
    finding,
    reproduce_command,
    summarise,
    write_report,
)
from twin.sweeps.spec import expand, load_sweep


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "theta.toml"
    path.write_text(
        f'base = "{DEFAULT_SCENARIO}"\nruns = 15\nseed = 4\n[set]\nduration_s = 5.0\n'
        '[grid]\n"controller.kappa" = [0.015, 0.05]\n'
        '[random]\n"robot.range_m" = [0.5, 2.2]\n"robot.bearing_deg" = [5.0, 175.0]\n'
    )
    return load_sweep(path)


def fake_rows(spec, runs):
    """Rows with the real certificate of each run and made-up outcomes: uncertified runs that
    start below 0.6 m breach, run 3 fails, run 5 (whatever it is) breaches too."""
    rows = []
    for run in runs:
        s = load_scenario(spec.base, run.override_map())
        cert = certify(s.circles, s.robot.speed_mps, s.controller.delta, s.controller.kappa,
                       s.initial_range_m, s.initial_bearing_rad)
        row = {"run": run.index, "seed": run.seed, **dict(run.swept), **certificate_fields(cert),
               "initial_range_m": s.initial_range_m, "initial_bearing_rad": s.initial_bearing_rad}
        min_range = 0.45 + 0.01 * (run.index % 7)
        if not cert.certified and s.initial_range_m < 0.6:
            min_range = 0.35
        if run.index == 5:
            min_range = 0.3
        row.update(status="ok", error=None, min_range_m=min_range, safe=min_range >= 0.4,
                   aux_entries=run.index % 4)
        if run.index == 3:
            row.update(status="failed", error="RuntimeError: boom", min_range_m=None, safe=None)
        rows.append(row)
    return rows


def test_counts_agree_with_the_rows(spec):
    runs = expand(spec)
    rows = fake_rows(spec, runs)
    summary = summarise(spec, runs, rows, safety_m=0.4)
    ok = [r for r in rows if r["status"] == "ok"]
    breached = [r for r in ok if r["safe"] is False]
    assert summary["runs"] == summary["planned_runs"] == 30 and summary["complete"]
    assert summary["failed_runs"] == 1 and summary["ok"] == 29
    assert summary["certified"] == sum(r["certified"] for r in rows)
    assert summary["certified"] + summary["uncertified"] == 30
    assert summary["in_theta"] == sum(r["in_theta"] for r in rows)
    assert summary["violations_certified"] == sum(r["certified"] for r in breached)
    assert summary["violations_uncertified"] == sum(not r["certified"] for r in breached)
    assert len(summary["breaches"]) == len(breached)
    listed = [b["min_range_m"] for b in summary["breaches"]]
    assert listed == sorted(r["min_range_m"] for r in breached)
    assert summary["worst_closest_approach_m"] == min(r["min_range_m"] for r in ok)
    certified_ok = [r["min_range_m"] for r in ok if r["certified"]]
    assert summary["worst_closest_approach_certified_m"] == min(certified_ok)
    outside = [r["min_range_m"] for r in ok if not r["in_theta"]]
    assert summary["worst_closest_approach_outside_theta_m"] == min(outside)
    assert summary["failures"][0]["run"] == 3 and "boom" in summary["failures"][0]["error"]


def test_entry_counts_split_by_kappa_regime(spec):
    runs = expand(spec)
    rows = fake_rows(spec, runs)
    entries = summarise(spec, runs, rows, safety_m=0.4)["aux_entries"]
    done = [r for r in rows if r["status"] == "ok"]
    defined = [r for r in done if r["kappa_ratio"] is not None]
    above = [r for r in defined if r["kappa_ratio"] >= 1]
    proven = [r for r in above if r["single_entry_proven"]]
    assert entries["proven"]["runs"] == len(proven)
    assert entries["theorem6_only"]["runs"] == len(above) - len(proven)
    assert entries["below_threshold"]["runs"] == len(defined) - len(above)
    assert entries["threshold_undefined"] == len(done) - len(defined)
    assert entries["theorem6_contradictions"] == [r["run"] for r in above if r["aux_entries"] > 1]
    assert entries["proven_contradictions"] == [r["run"] for r in proven if r["aux_entries"] > 1]
    for regime in ("proven", "theorem6_only", "below_threshold"):
        group = entries[regime]
        assert group["at_most_once"] + group["more_than_once"] == group["runs"]


def test_finding_is_one_sentence_with_the_numbers(spec):
    runs = expand(spec)
    summary = summarise(spec, runs, fake_rows(spec, runs), safety_m=0.4)
    text = finding(summary)
    assert text.count(".") >= 1 and text.endswith(".") and "\n" not in text
    assert text.startswith(f"{summary['violations_certified']} of {summary['certified']} certified")
    assert "r_s = 0.4 m" in text and "1 run failed" in text
    # each breach count carries its rate over the finished runs and the 95 % Wilson interval
    for name in ("certified", "not certified"):
        group = next(g for g in summary["groups"] if g["group"] == name)
        finished = group["runs"] - group["failed"]
        rate = wilson(group["breached"], finished)
        assert f"{group['breached']}/{finished} finished: {rate.short()}" in text


def test_exit_status():
    base = {"violations_certified": 0, "failed_runs": 0}
    assert exit_status(base) == 0
    assert exit_status({**base, "violations_certified": 1}) == 1
    assert exit_status({**base, "failed_runs": 2}) == 1


def test_reproduce_command_rebuilds_the_same_scenario(spec):
    runs = expand(spec)
    run = runs[7]
    words = shlex.split(reproduce_command(spec, run))
    assert words[:2] == ["twin", "run"]
    sets = [words[i + 1] for i, w in enumerate(words) if w == "--set"]
    scenario = load_scenario(words[2], parse_overrides(sets))
    expected = load_scenario(spec.base, run.override_map())
    assert scenario_to_dict(scenario) == scenario_to_dict(expected)
    assert scenario.seed == run.seed
    assert scenario.initial_range_m == pytest.approx(dict(run.swept)["robot.range_m"], abs=1e-12)


def test_report_files(tmp_path, spec):
    runs = expand(spec)
    rows = fake_rows(spec, runs)
    out = tmp_path / "out"
    out.mkdir()
    summary = write_report(out, spec, runs, rows, {"executor": "test", "workers": 1})
    on_disk = json.loads((out / "sweep.json").read_text())
    assert on_disk["violations_certified"] == summary["violations_certified"]
    assert on_disk["finding"] == summary["finding"]
    text = (out / "report.md").read_text()
    assert summary["finding"] in text
    for name in ("plane.png", "closest_approach.png", "aux_entries.png", "by_grid.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({name})" in text
    assert "twin run" in text and "RuntimeError: boom" in text
    assert "## Breaches of the safety circle" in text
    entries = summary["aux_entries"]["proven"]
    once = wilson(entries["at_most_once"], entries["runs"]).text()
    assert f"| {entries['runs']} | {once} |" in text  # the at-most-once share with its interval


def test_partial_sweep_is_reported_as_such(spec):
    runs = expand(spec)
    rows = fake_rows(spec, runs)[:10]
    summary = summarise(spec, runs, rows, safety_m=0.4)
    assert not summary["complete"] and summary["runs"] == 10
    assert "10 of 30 planned runs" in summary["finding"]
