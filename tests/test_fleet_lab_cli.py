"""The fleet through the real commands: ``twin serve``, ``twin lab`` and ``twin dryrun`` on a
``[[robots]]`` scenario file (wall clock, loopback; bounds generous: the machine is shared)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

TWIN = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())"]
FLEET_TOML = """
name = "fleet2_moving"
duration_s = 3.0
seed = 1

[target]
motion = "constant_velocity"
velocity_mps = [0.01, 0.0]

[robot]
speed_mps = 0.6

[circles]
desired_m = 1.0
auxiliary_m = 0.7
safety_m = 0.4

[controller]
law = "blf"
delta = 0.5
kappa = 0.015
direction = "cw"
rate_hz = 50.0

[[robots]]
name = "kha"
x_m = 1.0
y_m = 0.8
bearing_deg = 38.0

[[robots]]
name = "khb"
x_m = -1.0
y_m = -0.8
bearing_deg = 38.0
"""


def fleet_file(tmp_path: Path) -> Path:
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET_TOML)
    return path


def test_twin_lab_refuses_a_missing_robot_before_connecting(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run([*TWIN, "lab", str(fleet_file(tmp_path)), "--qtm", "127.0.0.1:9",
                           "--robot", "kha=127.0.0.1:9", "--out", str(out)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "--robot" in done.stderr and "khb" in done.stderr and "no endpoint" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize("server", ["python", "c"])
def test_twin_serve_announces_one_endpoint_per_robot(tmp_path, server):
    argv = [*TWIN, "serve", str(fleet_file(tmp_path)), "--set", "duration_s=0.5", "--start",
            "now", "--qtm-port", "0", "--robot-port", "0", "--linger-s", "0", "--no-discovery",
            "--robot-server", server, "--truth", str(tmp_path / "twin" / "truth.csv")]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    robots = [re.search(r"robot (\w+)=127.0.0.1:(\d+)$", line) for line in lines[:2]]
    assert [m[1] for m in robots] == ["kha", "khb"] and robots[0][2] != robots[1][2]
    assert lines[2].startswith("twin serve: ready")
    assert f"robot=127.0.0.1:{robots[0][2]}" in lines[2]
    serve = json.loads((tmp_path / "twin" / "serve.json").read_text())
    assert {n: r["port"] for n, r in serve["robots"].items()} == {
        m[1]: int(m[2]) for m in robots}
    for name in ("kha", "khb"):
        assert (tmp_path / "twin" / "robots" / name / "truth.csv").is_file()
    refused = subprocess.run([*argv[:-2], "--body", "k"], capture_output=True, text=True,
                             timeout=60)
    assert refused.returncode == 2 and "--body" in refused.stderr


def test_twin_dryrun_of_two_robots_writes_and_judges_each(tmp_path):
    out = tmp_path / "dry"
    done = subprocess.run([*TWIN, "dryrun", str(fleet_file(tmp_path)), "--out", str(out),
                           "--no-record"], capture_output=True, text=True, timeout=180)
    report = json.loads((out / "dryrun.json").read_text())
    assert set(report["robots"]) == {"kha", "khb"}
    assert done.returncode == (0 if report["pass"] else 1), done.stderr
    summary = json.loads((out / "summary.json").read_text())
    for name in ("kha", "khb"):
        robot = summary["robots"][name]
        skipped = robot["lab"]["skipped_ticks"]
        assert robot["status"] == ("degraded" if skipped else "ok")
        assert robot["ticks"] + skipped == 150 and robot["lab"]["stop_sent"]
        for file in ("trace.csv", "ticks.csv", "frames.csv", "target_frames.csv"):
            assert (out / "robots" / name / file).is_file()
        assert (out / "twin" / "robots" / name / "truth.csv").is_file()
    assert summary["fleet"]["min_robot_distance_m"] > 1.0
    assert (out / "offline" / "summary.json").is_file() and (out / "fleet.csv").is_file()
