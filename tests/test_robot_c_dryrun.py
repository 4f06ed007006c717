"""``twin dryrun --robot-server c``: the robot's own C server (host build) drives the twin."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

TWIN = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())"]


@pytest.mark.usefixtures("c_robot_server")
def test_dryrun_with_the_c_robot_server(tmp_path):
    out = tmp_path / "dry"
    done = subprocess.run([*TWIN, "dryrun", "--out", str(out), "--set", "duration_s=4",
                           "--no-expect", "--no-record", "--robot-server", "c"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads((out / "dryrun.json").read_text())
    assert report["pass"]
    serve_log = (out / "twin" / "serve.log").read_text()
    assert "khepera-server: listening on 127.0.0.1:" in serve_log
    assert "khepera-server: shutting down: wheels to 0" in serve_log
    served = json.loads((out / "twin" / "serve.json").read_text())
    assert served["wheel_commands"] >= 150  # 4 s at 50 Hz, every D through kh4_set_speed
    lab = json.loads((out / "summary.json").read_text())
    assert lab["lab"]["stop_sent"] and lab["status"] == "ok"
