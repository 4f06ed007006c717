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
    # The C server's path is what this test is about; the 2 cm agreement is test_dryrun's (at
    # load 4 on 2 cores the first entry's closest approach moved 3.9 cm with the loop timing).
    done = subprocess.run([*TWIN, "dryrun", "--out", str(out), "--set", "duration_s=4",
                           "--no-expect", "--no-record", "--robot-server", "c",
                           "--tolerance-m", "0.05"],
                          capture_output=True, text=True, timeout=120)
    report = json.loads((out / "dryrun.json").read_text())
    lab = json.loads((out / "summary.json").read_text())
    # A wall-clock run: on a loaded machine the 50 Hz loop may skip a tick; the run then says
    # degraded (exit 1) and names it, and its entries and closest approach are the loop timing's
    # (at load 7 on 2 cores, one tick skipped: no entry where offline had one, 11.3 cm from
    # offline). Every other check must pass whatever the load; on a quiet machine, all of them.
    timing = {"the lab run ended normally", "entered the auxiliary circle as offline did",
              "closest approach within 0.05 m of offline"}
    if lab["status"] == "degraded":
        assert all("ticks skipped" in reason for reason in lab["lab"]["degraded"]), lab["error"]
        checks = [c for c in report["checks"] if c["rule"] not in timing]
        assert len(checks) == len(report["checks"]) - len(timing), report["checks"]
    else:
        assert done.returncode == 0 and report["pass"], done.stderr
        checks = report["checks"]
    assert all(c["pass"] for c in checks), report["checks"]
    serve_log = (out / "twin" / "serve.log").read_text()
    assert "khepera-server: listening on 127.0.0.1:" in serve_log
    assert "khepera-server: shutting down: wheels to 0" in serve_log
    served = json.loads((out / "twin" / "serve.json").read_text())
    assert served["wheel_commands"] >= 150  # 4 s at 50 Hz, every D through kh4_set_speed
    assert lab["lab"]["stop_sent"]

    # The dry-run's lab folder replays: the twin predicts its own C-driven wheels closely.
    done = subprocess.run([*TWIN, "replay", str(out), "--horizons", "1,2"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    horizons = json.loads((out / "replay" / "replay.json").read_text())["horizons"]
    assert horizons["1"]["segments"] >= 2
    # 2.2 mm on a quiet machine, 7.2 mm at load 10 on 2 cores: the C loop is real time here
    assert 0 < horizons["1"]["position_rms_m"] < 0.02
    assert 0 < horizons["1"]["wheel_rms_mps"] < 0.02
