"""The lab runner over real loopback sockets: a synthetic QTM stream, a recording robot endpoint.

The synthetic robot circles the target at r = 1 m (or sits where a test puts it); the robot
endpoint records every command with its arrival time. Interlocks are checked through the sockets:
stale-frame watchdog, geofence, wheel clamp, QTM loss, pre-flight, and Ctrl-C on ``twin lab``.
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import subprocess
import sys
import threading
import time

import pytest

from twin.errors import ScenarioError
from twin.lab import robot_protocol as rp
from twin.lab.runner import RunnerConfig, run_lab
from twin.paths import DEFAULT_SCENARIO
from twin.qtm import protocol as qp
from twin.qtm.server import QtmServer, QtmServerConfig
from twin.scenario import load_scenario
from twin.standin.loop_thread import LoopThread
from twin.standin.robot_server import RobotServer, RobotServerConfig

RATE_HZ = 100.0


def circle_pose(t_s: float) -> tuple[float, float, float]:
    """Clockwise circle of radius 1 m about the origin at 0.6 m/s: (x, y, yaw)."""
    angle = -0.6 * t_s
    return math.cos(angle), math.sin(angle), angle - math.pi / 2


class Producer(threading.Thread):
    """Publish ``pose(t)`` at 100 Hz until ``stall()`` (frames stop) or ``halt``."""

    def __init__(self, server: QtmServer, pose=circle_pose, occluded: bool = False) -> None:
        super().__init__(daemon=True)
        self.server, self.pose, self.occluded = server, pose, occluded
        self.halt = threading.Event()
        self.stalled = threading.Event()
        self.last_publish = 0.0

    def stall(self) -> None:
        self.stalled.set()

    def run(self) -> None:
        start, n = time.monotonic(), 0
        while not self.halt.is_set():
            n += 1
            if not self.stalled.is_set():
                x, y, yaw = self.pose(n / RATE_HZ)
                body = qp.occluded_body() if self.occluded else qp.pose_to_body6d(x, y, 0.05, yaw)
                self.server.publish(qp.QtmFrame(n * 10_000, n, (body,)))
                self.last_publish = time.monotonic()
            time.sleep(max(0.0, start + n / RATE_HZ - time.monotonic()))


class RecordingRobot(RobotServer):
    """A robot endpoint that logs (monotonic time, command) for every accepted command."""

    def __init__(self) -> None:
        self.log: list[tuple[float, object]] = []
        self.speeds = (0, 0)
        super().__init__(self._set, lambda: self.speeds,
                         RobotServerConfig(port=0, timeout_ms=60_000))

    def _set(self, left: int, right: int) -> None:
        self.speeds = (left, right)

    def _execute(self, command, writer):
        self.log.append((time.monotonic(), command))
        return super()._execute(command, writer)

    def drives(self) -> list[tuple[float, rp.SetSpeeds]]:
        return [(t, c) for t, c in self.log if isinstance(c, rp.SetSpeeds)]


class Lab:
    """QTM server + producer + recording robot on a loop thread."""

    def __init__(self, pose=circle_pose, occluded: bool = False) -> None:
        self.thread = LoopThread()
        self.qtm = QtmServer(QtmServerConfig(port=0, body_names=("khepera",),
                                             frequency_hz=RATE_HZ))
        self.robot = RecordingRobot()
        self.thread.run(self.qtm.start())
        self.thread.run(self.robot.start())
        self.producer = Producer(self.qtm, pose, occluded)
        self.producer.start()

    def config(self, **kw) -> RunnerConfig:
        return RunnerConfig(qtm_port=self.qtm.port, robot_port=self.robot.port, **kw)

    def close(self) -> None:
        self.producer.halt.set()
        self.producer.join()
        self.thread.run(self.qtm.close())
        self.thread.run(self.robot.close())
        self.thread.stop()


@pytest.fixture
def lab():
    setup = Lab()
    yield setup
    setup.close()


def scenario(duration_s: float = 2.0, *extra: str):
    return load_scenario(DEFAULT_SCENARIO, [f"duration_s={duration_s}", *extra])


def test_stalled_stream_stops_the_robot_within_the_watchdog_time(lab):
    sc = scenario(2.0)
    threading.Timer(1.0, lab.producer.stall).start()
    result = asyncio.run(run_lab(sc, lab.config(max_wheel_units=600)))
    s = result.summary
    assert s["status"] == "ok"
    drives = lab.robot.drives()
    last_frame = lab.producer.last_publish
    moving_before = [c for t, c in drives if t < last_frame]
    assert moving_before and all((c.left, c.right) != (0, 0) for c in moving_before[1:])
    stop_t = next(t for t, c in drives if t > last_frame and (c.left, c.right) == (0, 0))
    stale_s, period_s = sc.controller.stale_after_s, 1 / sc.controller.rate_hz
    print(f"watchdog stop {1000 * (stop_t - last_frame):.1f} ms after the last frame")
    assert stop_t - last_frame <= stale_s + 2 * period_s + 0.02
    assert all((c.left, c.right) == (0, 0) for t, c in drives if t >= stop_t)
    assert s["watchdog_stops"] == 1
    assert any(e.kind == "watchdog_stop" for e in result.trace.events)
    # the wheel clamp acted: 0.6 m/s is 885 units, clamped to 600
    assert max(max(abs(c.left), abs(c.right)) for _, c in drives) == 600
    assert s["saturated_fraction"] > 0.3
    assert isinstance(lab.robot.log[-1][1], rp.Stop)  # the final stop command
    assert s["lab"]["stop_sent"] and s["lab"]["late_ticks"] >= 0


def test_geofence_near_the_safety_circle_stops_at_the_first_tick():
    setup = Lab(pose=lambda t: (0.41, 0.0, math.pi / 2))
    try:
        result = asyncio.run(run_lab(scenario(2.0), setup.config()))
    finally:
        setup.close()
    s = result.summary
    assert s["status"] == "error" and "geofence" in s["error"]
    assert s["lab"]["interlock"].startswith("geofence: range 0.41")
    assert all((c.left, c.right) == (0, 0) for _, c in setup.robot.drives())
    assert isinstance(setup.robot.log[-1][1], rp.Stop)
    assert s["ticks"] == 1


def test_geofence_outside_the_arena():
    setup = Lab(pose=lambda t: (3.0, 0.0, 0.0))
    try:
        result = asyncio.run(run_lab(scenario(1.0), setup.config()))
    finally:
        setup.close()
    assert "arena radius" in result.summary["error"]
    assert isinstance(setup.robot.log[-1][1], rp.Stop)


def test_qtm_loss_mid_run_is_an_error_and_still_stops(lab):
    threading.Timer(0.8, lambda: lab.thread.run(lab.qtm.close())).start()
    result = asyncio.run(run_lab(scenario(3.0), lab.config()))
    s = result.summary
    assert s["status"] == "error" and "QTM connection lost" in s["error"]
    assert isinstance(lab.robot.log[-1][1], rp.Stop)
    assert 0.6 < s["duration_s"] < 1.5


def test_preflight_needs_a_tracked_body():
    setup = Lab(occluded=True)
    try:
        result = asyncio.run(run_lab(scenario(1.0), setup.config(preflight_timeout_s=0.5)))
    finally:
        setup.close()
    s = result.summary
    assert s["status"] == "error" and "pre-flight" in s["error"]
    assert s["ticks"] == 0
    assert not setup.robot.drives()
    assert isinstance(setup.robot.log[-1][1], rp.Stop)


def test_runner_config_refuses_a_clamp_above_the_hardware_limit():
    with pytest.raises(ScenarioError, match="max_wheel_units"):
        RunnerConfig(max_wheel_units=1500)
    with pytest.raises(ScenarioError, match="schedule"):
        RunnerConfig(schedule="random")


def test_unknown_body_and_unreachable_qtm(lab):
    missing = asyncio.run(run_lab(scenario(1.0), lab.config(body="nobody")))
    assert "'nobody' not in QTM's 6D settings" in missing.summary["error"]
    unreachable = asyncio.run(run_lab(scenario(1.0), RunnerConfig(qtm_port=1, robot_port=1)))
    assert "cannot connect to QTM" in unreachable.summary["error"]
    assert unreachable.summary["lab"]["stop_sent"] is False


def test_ctrl_c_on_twin_lab_sends_a_stop(lab, tmp_path):
    argv = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())",
            "lab", "--set", "duration_s=30", "--no-record", "--out", str(tmp_path),
            "--qtm", f"127.0.0.1:{lab.qtm.port}", "--robot", f"127.0.0.1:{lab.robot.port}"]
    process = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20
    while len(lab.robot.drives()) < 25 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(lab.robot.drives()) >= 25, "twin lab never started driving"
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=20)
    assert process.returncode == 130, stderr
    last_drive = max(t for t, _ in lab.robot.drives())
    stops = [t for t, c in lab.robot.log if isinstance(c, rp.Stop)]
    assert stops and stops[-1] > last_drive
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "error" and "interrupted" in summary["error"]
    assert summary["lab"]["stop_sent"] is True
    assert (tmp_path / "trace.csv").stat().st_size > 1000
