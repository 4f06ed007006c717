"""The lab runner over real loopback sockets, in virtual time: a synthetic QTM stream, a
recording robot endpoint, the runner, all on one ``VirtualClock`` loop.

The synthetic robot circles the target at r = 1 m (or sits where a test puts it); the robot
endpoint records every command with its arrival time on the clock. Interlocks are checked
through the sockets (stale-frame watchdog, geofence, wheel clamp, QTM loss, pre-flight), and so
are the connect phase's timeouts and a run that stalls. Virtual time makes each outcome exact
and each run take a fraction of its length; Ctrl-C and SIGTERM on ``twin lab`` are wall-clock
runs of the real command.
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass

import pytest

from twin.cli import EXIT_FAILED
from twin.cli.run import verdict
from twin.clock import VirtualClock, elapse
from twin.errors import ScenarioError
from twin.lab import robot_protocol as rp
from twin.lab.runner import LabConnectError, LabRunner, RunnerConfig
from twin.paths import DEFAULT_SCENARIO
from twin.qtm import protocol as qp
from twin.qtm.server import QtmServer, QtmServerConfig
from twin.scenario import load_scenario
from twin.standin.loop_thread import LoopThread
from twin.standin.robot_server import RobotServer, RobotServerConfig

RATE_HZ = 100.0
TWIN = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())"]


def circle_pose(t_s: float) -> tuple[float, float, float]:
    """Clockwise circle of radius 1 m about the origin at 0.6 m/s: (x, y, yaw)."""
    angle = -0.6 * t_s
    return math.cos(angle), math.sin(angle), angle - math.pi / 2


class RecordingRobot(RobotServer):
    """A robot endpoint that logs (clock time, command) for every accepted command."""

    def __init__(self, clock=None, timeout_ms: int = 60_000, **kw) -> None:
        self.log: list[tuple[float, object]] = []
        self.speeds = (0, 0)
        self.driving = threading.Event()  # set at the 25th D (the Ctrl-C test waits for it)
        extra = {} if clock is None else {"clock": clock}
        super().__init__(self._set, lambda: self.speeds,
                         RobotServerConfig(port=0, timeout_ms=timeout_ms, **kw), **extra)

    def _set(self, left: int, right: int) -> None:
        self.speeds = (left, right)

    def _execute(self, command, writer):
        self.log.append((self.clock.now(), command))
        if len(self.drives()) >= 25:
            self.driving.set()
        return super()._execute(command, writer)

    def drives(self) -> list[tuple[float, rp.SetSpeeds]]:
        return [(t, c) for t, c in self.log if isinstance(c, rp.SetSpeeds)]


@dataclass
class Outcome:
    """What a virtual lab run left: the runner (its summary), the robot's log, the producer's
    last publish time [s], the clock."""

    runner: LabRunner
    robot: RecordingRobot
    last_publish_s: float
    clock: VirtualClock
    error: BaseException | None = None

    @property
    def summary(self) -> dict:
        return self.runner.summary


def lab_run(duration_s: float = 2.0, *, pose=circle_pose, occluded: bool = False,
            stall_at_s: float | None = None, close_qtm_at_s: float | None = None,
            before_tick: Callable[[LabRunner, int], None] | None = None,
            robot_timeout_ms: int = 60_000, scenario_extra: tuple[str, ...] = (),
            **config) -> Outcome:
    """QTM server + a 100 Hz producer task + recording robot + the runner on a virtual clock.

    stall_at_s: the producer stops publishing then; close_qtm_at_s: the QTM server closes then;
    before_tick(runner, k): called before each controller tick (a stall advances the clock).
    """
    clock = VirtualClock()
    sc = scenario(duration_s, *scenario_extra)
    qtm = QtmServer(QtmServerConfig(port=0, body_names=("khepera",), frequency_hz=RATE_HZ),
                    clock=clock)
    robot = RecordingRobot(clock, robot_timeout_ms)
    last = [math.nan]

    async def produce() -> None:
        start, n = clock.now(), 0
        while True:
            n += 1
            t = n / RATE_HZ
            if close_qtm_at_s is not None and t >= close_qtm_at_s:
                await qtm.close()
                return
            if stall_at_s is None or t < stall_at_s:
                x, y, yaw = pose(t)
                body = qp.occluded_body() if occluded else qp.pose_to_body6d(x, y, 0.05, yaw)
                qtm.publish(qp.QtmFrame(n * 10_000, n, (body,)))
                last[0] = clock.now()
            await clock.sleep_until(start + t)

    async def main() -> Outcome:
        await qtm.start()
        await robot.start()
        producer = asyncio.get_running_loop().create_task(produce())
        runner = LabRunner(sc, RunnerConfig(qtm_port=qtm.port, robot_port=robot.port,
                                            **config), clock=clock)
        if before_tick is not None:
            tick = runner.controller.tick
            count = [0]

            def stalling(*args):
                before_tick(runner, count[0])
                count[0] += 1
                return tick(*args)

            runner.controller.tick = stalling
        error = None
        try:
            await runner.run()
        except LabConnectError as exc:
            error = exc
        producer.cancel()
        await robot.close()
        await qtm.close()
        return Outcome(runner, robot, last[0], clock, error)

    return clock.run(main())


def scenario(duration_s: float = 2.0, *extra: str):
    return load_scenario(DEFAULT_SCENARIO, [f"duration_s={duration_s}", *extra])


def test_stalled_stream_stops_the_robot_within_the_watchdog_time():
    out = lab_run(2.0, stall_at_s=1.0, max_wheel_units=600)
    s, sc = out.summary, scenario(2.0)
    assert s["status"] == "ok"
    drives = out.robot.drives()
    moving_before = [c for t, c in drives if t < out.last_publish_s]
    assert moving_before and all((c.left, c.right) != (0, 0) for c in moving_before[1:])
    stop_t = next(t for t, c in drives if t > out.last_publish_s and (c.left, c.right) == (0, 0))
    stale_s, period_s = sc.controller.stale_after_s, 1 / sc.controller.rate_hz
    # the first tick at which the newest frame is older than stale_after_s sends the stop
    assert stale_s < stop_t - out.last_publish_s <= stale_s + period_s + 1e-9
    assert all((c.left, c.right) == (0, 0) for t, c in drives if t >= stop_t)
    assert s["watchdog_stops"] == 1
    assert any(e.kind == "watchdog_stop" for e in out.runner.trace.events)
    # the wheel clamp acted: 0.6 m/s is 885 units, clamped to 600
    assert max(max(abs(c.left), abs(c.right)) for _, c in drives) == 600
    assert s["saturated_fraction"] > 0.3
    assert isinstance(out.robot.log[-1][1], rp.Stop)  # the final stop command
    lab = s["lab"]
    assert lab["stop_sent"] and lab["late_ticks"] == 0 and lab["skipped_ticks"] == 0
    assert s["ticks"] == 100 and lab["degraded"] == []


def test_geofence_near_the_safety_circle_stops_at_the_first_tick():
    out = lab_run(2.0, pose=lambda t: (0.41, 0.0, math.pi / 2))
    s = out.summary
    assert s["status"] == "error" and "geofence" in s["error"]
    assert s["lab"]["interlock"].startswith("geofence: range 0.41")
    assert all((c.left, c.right) == (0, 0) for _, c in out.robot.drives())
    assert isinstance(out.robot.log[-1][1], rp.Stop)
    assert s["ticks"] == 1


def test_geofence_outside_the_arena():
    out = lab_run(1.0, pose=lambda t: (3.0, 0.0, 0.0))
    assert "arena radius" in out.summary["error"]
    assert isinstance(out.robot.log[-1][1], rp.Stop)


def test_qtm_loss_mid_run_is_an_error_and_still_stops():
    out = lab_run(3.0, close_qtm_at_s=0.8)
    s = out.summary
    assert s["status"] == "error" and "QTM connection lost" in s["error"]
    assert isinstance(out.robot.log[-1][1], rp.Stop)
    assert 0.75 < s["duration_s"] < 0.85  # the first tick after the loss ends the run


def test_preflight_needs_a_tracked_body():
    out = lab_run(1.0, occluded=True, preflight_timeout_s=0.5)
    s = out.summary
    assert s["status"] == "error" and "pre-flight" in s["error"]
    assert s["ticks"] == 0 and s["safe"] is None  # nothing ran: neither safe nor unsafe
    assert not out.robot.drives()
    assert isinstance(out.robot.log[-1][1], rp.Stop)


def test_runner_config_refuses_a_clamp_above_the_hardware_limit():
    with pytest.raises(ScenarioError, match="max_wheel_units"):
        RunnerConfig(max_wheel_units=1500)
    with pytest.raises(ScenarioError, match="schedule"):
        RunnerConfig(schedule="random")


def test_unknown_body_is_a_connect_error_and_leaves_no_summary():
    out = lab_run(1.0, body="nobody")
    assert isinstance(out.error, LabConnectError)
    assert "'nobody' not in QTM's 6D settings" in str(out.error)
    assert out.runner.summary is None and not out.robot.log


def test_a_ten_second_stall_in_a_tick_degrades_the_run_and_exits_non_zero():
    """Issue 27 case 8: the robot's timeout stops the wheels, ~500 ticks are skipped; the run
    says ``degraded`` (not ok) and ``twin lab`` would exit 1."""

    def stall(runner: LabRunner, k: int) -> None:
        if k == 100:
            runner.clock.advance(10.0)

    out = lab_run(12.0, before_tick=stall, robot_timeout_ms=250, robot_timeout_s=0.25)
    s, lab = out.summary, out.summary["lab"]
    assert out.robot.timeouts == 1  # the robot's own timeout fired during the stall
    assert s["status"] == "degraded" and verdict(s, False) == EXIT_FAILED
    # 600 ticks of 12 s; after the stall at t = 2 s, the tick of 2.02 s runs late (at 12.00 s)
    # and those of 2.04 ... 11.98 s are skipped: 498, as the issue found on a real stall
    assert lab["skipped_ticks"] == 498 and s["ticks"] == 102
    assert lab["robot_timeout_gaps"] == 1 and lab["command_gap_max_s"] == pytest.approx(10.02)
    assert any("ticks skipped" in r for r in lab["degraded"])
    assert any("command timeout (0.25 s) fired 1 times" in r for r in lab["degraded"])
    assert "degraded: " in s["error"]


def test_a_last_tick_that_overruns_the_deadline_degrades_the_run():
    def stall(runner: LabRunner, k: int) -> None:
        if k == 99:  # the last tick of 2 s at 50 Hz
            runner.clock.advance(0.5)

    out = lab_run(2.0, before_tick=stall)
    lab = out.summary["lab"]
    assert out.summary["status"] == "degraded"
    assert lab["skipped_ticks"] == 0 and lab["overrun_s"] == pytest.approx(0.5, abs=0.021)
    assert any("after its deadline" in r for r in lab["degraded"])


# -- the connect phase: every wait has a timeout -------------------------------------------------
def silent_peer_run(answer_first: bool) -> tuple[LabConnectError, float]:
    """A QTM peer that accepts TCP and never answers (or answers only the version command):
    the lab's connect phase must give up after its timeout. -> (error, virtual seconds taken)."""
    clock = VirtualClock()

    async def peer(reader, writer):
        packets = qp.PacketReader()
        answered = not answer_first
        while data := await reader.read(4096):
            for _ in packets.feed(data):
                if not answered:
                    writer.write(qp.encode_command("Version set to 1.25"))
                    answered = True

    async def main():
        server = await asyncio.start_server(peer, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        runner = LabRunner(scenario(1.0), RunnerConfig(qtm_port=port, robot_port=1,
                                                       connect_timeout_s=3.0), clock=clock)
        start = clock.now()
        with pytest.raises(LabConnectError) as caught:
            await runner.run()
        server.close()
        return caught.value, clock.now() - start

    return clock.run(main())


def test_a_qtm_that_never_answers_the_version_times_out():
    error, took_s = silent_peer_run(answer_first=False)
    assert "no answer to the version handshake within 3 s" in str(error)
    assert took_s == pytest.approx(3.0, abs=0.01)


def test_a_qtm_that_never_answers_get_parameters_times_out():
    error, took_s = silent_peer_run(answer_first=True)
    assert "no answer to GetParameters 6D within 3 s" in str(error)
    assert took_s == pytest.approx(3.0, abs=0.01)


@pytest.mark.parametrize(("swap", "words"), [
    ("both", "QTM at 127.0.0.1:{robot}: no answer to the version handshake within 2 s"),
    ("robot", "cannot use the robot at 127.0.0.1:{qtm}: robot 127.0.0.1:{qtm} did not answer "
              "within 2.0 s"),
])
def test_qtm_and_robot_ports_swapped_is_a_connect_error(swap, words):
    """Issue 27, 4: QTM pointed at the robot's port (and the robot at QTM's), or only the robot
    at QTM's: a timeout, one line naming the peer, no summary."""
    clock = VirtualClock()

    async def main():
        qtm = QtmServer(QtmServerConfig(port=0), clock=clock)
        robot = RecordingRobot(clock)
        await qtm.start()
        await robot.start()
        try:
            qtm_port = robot.port if swap == "both" else qtm.port
            runner = LabRunner(scenario(1.0), RunnerConfig(
                qtm_port=qtm_port, robot_port=qtm.port, connect_timeout_s=2.0), clock=clock)
            with pytest.raises(LabConnectError) as caught:
                await runner.run()
            return caught.value, runner, qtm.port, robot.port
        finally:
            await robot.close()
            await qtm.close()

    error, runner, qtm_port, robot_port = clock.run(main())
    assert str(error) == words.format(qtm=qtm_port, robot=robot_port)
    assert runner.summary is None


def test_twin_lab_with_qtm_unreachable_exits_2_with_one_line_and_no_folder(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run([*TWIN, "lab", "--set", "duration_s=1", "--out", str(out),
                           "--qtm", "127.0.0.1:1", "--robot", "127.0.0.1:1"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        "twin lab: cannot connect to QTM at 127.0.0.1:1 (refused, unreachable, or not a QTM "
        "RT server)"]
    assert not out.exists()  # no run folder claiming `safe: False` for a run that never began


# -- signals on the real command (wall clock) ----------------------------------------------------
@pytest.fixture
def wall_lab():
    """QTM server + 100 Hz producer + recording robot on a loop thread, on the wall clock."""
    with LoopThread() as thread:
        qtm = QtmServer(QtmServerConfig(port=0, body_names=("khepera",), frequency_hz=RATE_HZ))
        robot = RecordingRobot()
        thread.run(qtm.start())
        thread.run(robot.start())

        async def produce():
            n = 0
            while True:
                n += 1
                x, y, yaw = circle_pose(n / RATE_HZ)
                qtm.publish(qp.QtmFrame(n * 10_000, n, (qp.pose_to_body6d(x, y, 0.05, yaw),)))
                await elapse(1 / RATE_HZ)

        producer = asyncio.run_coroutine_threadsafe(produce(), thread.loop)
        yield qtm, robot
        producer.cancel()
        thread.run(qtm.close())
        thread.run(robot.close())


@pytest.mark.parametrize(("sig", "words"), [(signal.SIGINT, "SIGINT, Ctrl-C"),
                                            (signal.SIGTERM, "SIGTERM")])
def test_a_signal_on_twin_lab_sends_a_stop_and_names_itself(wall_lab, tmp_path, sig, words):
    qtm, robot = wall_lab
    argv = [*TWIN, "lab", "--set", "duration_s=30", "--no-record", "--out", str(tmp_path / "r"),
            "--qtm", f"127.0.0.1:{qtm.port}", "--robot", f"127.0.0.1:{robot.port}"]
    process = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    assert robot.driving.wait(30), "twin lab never started driving"
    process.send_signal(sig)
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stderr
    last_drive = max(t for t, _ in robot.drives())
    stops = [t for t, c in robot.log if isinstance(c, rp.Stop)]
    assert stops and stops[-1] > last_drive
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["status"] == "error" and summary["error"] == f"interrupted ({words})"
    assert summary["lab"]["stop_sent"] is True
    assert (tmp_path / "r" / "trace.csv").stat().st_size > 1000
