"""The dry-run: ``twin serve`` + the lab runner on loopback, compared with the offline run.

The dry-run's logic (serve's pacing, the lab loop, the comparison) runs in virtual time: both
on one ``VirtualClock`` loop, deterministic, a 25 s scenario in a few seconds of CPU. One short
``twin dryrun`` runs the real command in real time (a smoke test with generous bounds: on a
loaded machine the lab loop may skip a tick, and then says so).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from twin.clock import VirtualClock
from twin.paths import SCENARIOS_DIR
from twin.recording.readback import read_run
from twin.scenario import load_scenario
from twin.standin.dryrun import DryRunOptions, run_dryrun

TWIN = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())"]
MULTI = SCENARIOS_DIR / "paper_multi_entry.toml"


def dryrun(tmp_path, *args: str, timeout_s: float = 120) -> tuple[subprocess.CompletedProcess,
                                                                  dict]:
    out = tmp_path / "dry"
    done = subprocess.run([*TWIN, "dryrun", "--out", str(out), *args], capture_output=True,
                          text=True, timeout=timeout_s)
    report = out / "dryrun.json"
    return done, json.loads(report.read_text()) if report.exists() else {}


def virtual_dryrun(out, overrides: tuple[str, ...], record: bool = False):
    """The dry-run of ``paper_multi_entry`` with ``overrides`` in virtual time, into ``out``."""
    scenario = load_scenario(MULTI, list(overrides))
    options = DryRunOptions(str(MULTI), overrides, record=record, schedule="scenario")
    clock = VirtualClock()
    lab, report = run_dryrun(scenario, options, out, clock=clock)
    return lab, report, clock


def test_short_twin_dryrun_writes_everything_and_judges_expectations(tmp_path):
    """Wall clock: the real command, its child ``twin serve``, its files and exit code."""
    done, report = dryrun(tmp_path, "--set", "duration_s=4")
    out = tmp_path / "dry"
    for name in ("scenario.toml", "summary.json", "trace.csv", "run.rrd", "run.mcap",
                 "offline/summary.json", "offline/trace.csv", "twin/truth.csv",
                 "twin/serve.json", "dryrun.json"):
        assert (out / name).is_file(), name
    # 4 s is too short to converge: the scenario's [expect] fails -> exit 1, as `twin run`
    assert done.returncode == 1, done.stderr
    assert "FAIL" in done.stderr and "converged" in done.stderr
    lab = json.loads((out / "summary.json").read_text())
    skipped = lab["lab"]["skipped_ticks"]
    # a loaded machine may skip a tick: the run then says degraded, never ok
    assert lab["status"] == ("degraded" if skipped else "ok")
    assert lab["ticks"] + skipped == 200 and lab["lab"]["stop_sent"]
    checks = {c["rule"]: c["pass"] for c in report["checks"]}
    assert checks["safe: the twin's robot stayed outside r_s"]
    # The closest approach is compared, not bounded, here: in real time it moves with the load
    # (10.8 cm at load 7 on 2 cores); the virtual-time dry-run below pins it to 2 mm.
    assert isinstance(report["closest_approach_delta_m"], float)
    assert read_run(out).problems == ()  # run.rrd and run.mcap read back like offline ones


def test_invalid_input_exits_2_before_anything_runs(tmp_path):
    done, report = dryrun(tmp_path, "--set", "controller.kappa=-1", timeout_s=30)
    assert done.returncode == 2
    assert "controller.kappa" in done.stderr
    assert not report


def test_paper_multi_entry_dryrun_is_safe_enters_and_matches_offline(tmp_path):
    lab, report, clock = virtual_dryrun(tmp_path / "a", ("duration_s=25",))
    checks = {c["rule"]: c for c in report["checks"]}
    assert all(c["pass"] for c in checks.values()), checks
    assert report["pass"] and report["notes"] == []
    figures = report["figures"]
    assert figures["aux_entries"]["twin_truth"] == figures["aux_entries"]["offline"] == 2
    assert figures["min_range_m"]["twin_truth"] > 0.4
    # on time to the nanosecond, the lab loop is the offline loop: the closest approach agrees
    # to the MoCap noise, not just the 2 cm tolerance
    assert abs(report["closest_approach_delta_m"]) <= 0.002
    timing = report["lab_timing"]
    assert timing["skipped_ticks"] == 0 and timing["late_ticks"] == 0
    assert timing["tick_late_max_s"] == 0.0 and timing["robot_rtt_max_s"] == 0.0
    assert figures["loop_period_mean_s"]["lab"] == pytest.approx(
        figures["loop_period_mean_s"]["offline"], abs=1e-9)
    assert lab["status"] == "ok" and lab["ticks"] == 1250
    assert 25.0 < clock.now() < 26.0  # scenario + linger, in virtual seconds
    serve = report["serve"]
    assert serve["frames_published"] == 2501 and serve["publish_late_max_s"] < 1e-9


def test_a_virtual_dryrun_is_deterministic_and_records(tmp_path):
    runs = [virtual_dryrun(tmp_path / name, ("duration_s=3",), record=True)
            for name in ("a", "b")]
    (_, report_a, _), (_, report_b, _) = runs
    for report in (report_a, report_b):
        for key in ("qtm", "robot"):  # the free ports differ
            report["lab_timing"].pop(key)
    assert report_a == report_b
    for name in ("trace.csv", "twin/truth.csv", "ticks.csv", "frames.csv", "wheels.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert read_run(tmp_path / "a").problems == ()
