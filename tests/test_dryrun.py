"""``twin dryrun`` end to end: serve + lab on loopback in real time, compared with offline."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from twin.recording.readback import read_run

TWIN = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())"]


def dryrun(tmp_path, *args: str, timeout_s: float = 120) -> tuple[subprocess.CompletedProcess,
                                                                  dict]:
    out = tmp_path / "dry"
    done = subprocess.run([*TWIN, "dryrun", "--out", str(out), *args], capture_output=True,
                          text=True, timeout=timeout_s)
    report = out / "dryrun.json"
    return done, json.loads(report.read_text()) if report.exists() else {}


ATTEMPTS = 3


def steady_dryrun(tmp_path, *args: str, timeout_s: float = 120):
    """``dryrun``, taken again (up to ATTEMPTS in all) while the dry-run itself reports that
    its closest approach disagreed on a lab loop jitterier than the scenario's model (its
    ``notes``): an overloaded machine, not the code path under test. -> (folder, done, report)."""
    for attempt in range(ATTEMPTS):
        folder = tmp_path / f"attempt{attempt}"
        folder.mkdir()
        done, report = dryrun(folder, *args, timeout_s=timeout_s)
        if report.get("pass") or not report.get("notes"):
            break
        print(f"attempt {attempt + 1}: {report['notes'][0]}")
    return folder, done, report


def test_short_dryrun_writes_everything_and_judges_expectations(tmp_path):
    folder, done, report = steady_dryrun(tmp_path, "--set", "duration_s=4")
    out = folder / "dry"
    for name in ("scenario.toml", "summary.json", "trace.csv", "run.rrd", "run.mcap",
                 "offline/summary.json", "offline/trace.csv", "twin/truth.csv",
                 "twin/serve.json", "dryrun.json"):
        assert (out / name).is_file(), name
    # 4 s is too short to converge: the scenario's [expect] fails -> exit 1, as `twin run`
    assert done.returncode == 1, done.stderr
    assert "FAIL" in done.stderr and "converged" in done.stderr
    assert report["pass"], report["checks"]
    lab = json.loads((out / "summary.json").read_text())
    # A loaded machine may miss a deadline; the runner skips it (never bursts) and counts it.
    skipped = lab["lab"]["skipped_ticks"]
    assert lab["status"] == "ok" and lab["ticks"] + skipped == 200 and skipped <= 4
    assert lab["lab"]["stop_sent"]
    assert abs(report["closest_approach_delta_m"]) < 0.02
    assert read_run(out).problems == ()  # run.rrd and run.mcap read back like offline ones


def test_invalid_input_exits_2_before_anything_runs(tmp_path):
    done, report = dryrun(tmp_path, "--set", "controller.kappa=-1", timeout_s=30)
    assert done.returncode == 2
    assert "controller.kappa" in done.stderr
    assert not report


@pytest.mark.slow
def test_paper_multi_entry_dryrun_is_safe_enters_and_matches_offline(tmp_path):
    _, done, report = steady_dryrun(tmp_path, "--set", "duration_s=25", "--no-expect",
                                    "--no-record", timeout_s=180)
    assert done.returncode == 0, done.stdout + done.stderr
    checks = {c["rule"]: c for c in report["checks"]}
    assert all(c["pass"] for c in checks.values()), checks
    figures = report["figures"]
    assert figures["aux_entries"]["twin_truth"] >= 1
    assert figures["min_range_m"]["twin_truth"] > 0.4
    assert abs(report["closest_approach_delta_m"]) <= 0.02
    timing = report["lab_timing"]
    assert timing["skipped_ticks"] <= 12  # under 1 % of 1250 ticks, even on a loaded machine
    assert figures["loop_period_mean_s"]["lab"] == pytest.approx(0.02, rel=0.01)
