"""`twin run` as a user runs it: files written, exit codes, --set, bad input, a failing run."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from twin.cli import main
from twin.recording.csv_sink import read_trace_csv
from twin.scenario import load_scenario

from .conftest import PAPER_MULTI

SHORT = ["--set", "duration_s=3", "--no-record", "--no-expect", "--quiet"]


def test_run_writes_the_run_folder(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT]) == 0
    summary = json.loads((out / "summary.json").read_text())
    trace = read_trace_csv(out / "trace.csv")
    assert summary["status"] == "ok" and summary["ticks"] == trace["t_s"].size == 150
    assert summary["certificate"]["certified"] is True
    resolved = load_scenario(out / "scenario.toml")
    assert resolved.duration_s == 3.0 and resolved.mocap.rate_hz == 100.0
    for key in (
        "scenario",
        "seed",
        "duration_s",
        "min_range_m",
        "min_hull_range_m",
        "aux_entries",
        "final_range_m",
        "final_bearing_deg",
        "final_turn_rate_radps",
        "max_wheel_speed_mps",
        "saturated_fraction",
        "stale_frames",
        "watchdog_stops",
        "converged_at_s",
        "safe",
        "certificate",
        "status",
        "expectations",
    ):
        assert key in summary


def test_trace_csv_round_trips_the_columns(tmp_path):
    out = tmp_path / "run"
    main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT])
    trace = read_trace_csv(out / "trace.csv")
    assert trace["t_ns"][1] > 0 and trace["inside_aux"].dtype == bool
    assert abs(trace["range_m"][0] - (1.0**2 + 0.8**2) ** 0.5) < 1e-3


def test_failed_expectation_exits_1_and_names_it(tmp_path, capsys):
    code = main(
        [
            "run",
            str(PAPER_MULTI),
            "--out",
            str(tmp_path / "r"),
            "--no-record",
            "--set",
            "duration_s=3",
        ]
    )
    assert code == 1
    err = capsys.readouterr().err
    assert "[FAIL] aux_entries >= 2" in err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--set", "controller.rate_hz=-5"], "controller.rate_hz = -5"),
        (["--set", "robot.range_m=0.3"], "safety circle"),
        (["--set", "physics.timestep_s=0.003"], "physics.timestep_s = 0.003"),
        (["--set", "nonsense"], "section.key=value"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_no_traceback(tmp_path, args, words):
    out = tmp_path / "never"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "twin.cli",
            "run",
            str(PAPER_MULTI),
            "--out",
            str(out),
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert words in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_unreadable_scenario_exits_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err
