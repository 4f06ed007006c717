"""The lab runner: stock ``qtm-rt`` frames in, the offline controller, wheel commands out.

Pointed at ``twin serve`` it is the dry-run; pointed at QTM and the robot it is the experiment.
Per tick k, on absolute deadlines t_k = k T_c of the runner's monotonic clock:

1. take the newest 6D frame of the robot's body that arrived since the start (NaN if occluded);
2. ``CircumnavigationController.tick`` (estimator, law, stale-frame watchdog, wheel units) -
   the very object offline runs use;
3. interlocks: geofence (stop if the measured range is below r_s + margin or beyond the arena
   radius; ends the run), wheel clamp (|units| <= ``max_wheel_units``);
4. send ``D,<left>,<right>`` and ``E`` without waiting (``RobotStream``: replies are read in
   the background, so a slow link never delays a tick; a refused command, a closed connection
   or no reply for ``reply_timeout_s`` ends the run), record the row.

Before the first tick the runner waits until the body is tracked (a pre-flight check), and sets
the robot's command timeout. A stop command is sent at the end, on any exception and on Ctrl-C
(through the open connection, else a fresh one). The trace has the offline columns; the pose
columns (``x_m``, ``range_m``, ...) hold the newest valid MoCap measurement, the only pose a lab
has; ``wheel_*_mps`` are the newest speeds the robot reported (one round trip old). The loop
measures its own timing. With a ``LabLog`` the run also leaves what a replay needs
(``lab_log``: per tick the frame used and the command's send time, every ``E`` reading with
its times, every QTM frame received).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from typing import Any

import numpy as np
import qtm_rt

from twin.clock import WALL, Clock, require_loop_clock
from twin.controller.controller import CircumnavigationController, ControlStep
from twin.errors import ScenarioError, TwinError
from twin.lab.frames import FrameReceiver, LabError, body_index
from twin.lab.interlocks import Geofence, LoopTiming, clamp_command
from twin.lab.lab_log import LabLog, RecordingStream
from twin.lab.lab_summary import json_safe, lab_section
from twin.lab.robot_client import RobotClient, RobotStream, send_stop_blocking
from twin.lab.runner_config import RunnerConfig
from twin.law.binding import law_columns
from twin.robot.drive import STOP, from_speed_units
from twin.robot.ranging import RadioRanging, RangeFeed
from twin.scenario import Scenario
from twin.scenario.streams import RunGenerators, tick_times_ns
from twin.trace.columns import Event, Trace, TraceSink
from twin.trace.run import RunResult, run_info
from twin.trace.summary import summarize
from twin.trace.writer import LAB_BLOCK_S, TraceWriter
from twin.units import NS_PER_S

LOG = logging.getLogger("twin.lab.runner")


class LabConnectError(LabError):
    """The connect phase of a lab run failed (a peer refused, timed out or is not what it should
    be): the run never started, nothing was written; ``twin lab`` says so in one line, exit 2."""

__all__ = ["LabConnectError", "LabRunner", "RunnerConfig", "refuse_offline_only", "run_lab",
           "within"]


def refuse_offline_only(scenario: Scenario) -> None:
    """``ScenarioError`` for what only the offline twin can run: an ``[ablation]`` (it feeds the
    law the ground truth, which a lab does not have) and ``ideal = true`` (ideal actuation is the
    simulated plant's; a robot takes integer wheel speeds)."""
    if scenario.ablation.active:
        raise ScenarioError("ablation.mode", scenario.ablation.mode,
                            "is offline only: a lab run has no ground truth to feed the law "
                            '(set ablation.mode = "none" or use twin run)')
    if scenario.ideal:
        raise ScenarioError("ideal", True, "is offline only: a lab robot is not ideal (its wheel "
                            "speeds are integer units with a clamp); use twin run")


class LabRunner:
    """One lab run: ``await connect()`` (optional), ``await run()`` -> RunResult.

    ``connect`` is the connect phase (QTM version and 6D settings, robot version and timeout);
    every wait in it has a timeout and any failure raises ``LabConnectError`` (one line) before
    a file is written. ``attach`` gives the sinks and the log once the run folder exists;
    ``run`` connects if that was not done, then streams, checks the body and loops. All times
    are read and slept on ``clock`` (the wall clock; a ``VirtualClock`` in tests).
    """

    def __init__(self, scenario: Scenario, config: RunnerConfig,
                 sinks: Sequence[TraceSink] = (), log: LabLog | None = None,
                 clock: Clock = WALL) -> None:
        refuse_offline_only(scenario)
        self.scenario = scenario
        self.clock = clock
        self.log = log
        self.config = config
        self.sinks = list(sinks)
        c = scenario.controller
        self.period_ns = c.period_ns
        self.trace = Trace(len(self.deadlines_ns()), law_columns(scenario))
        self.writer = TraceWriter(scenario, self.trace, [], block_s=LAB_BLOCK_S)
        self.timing = LoopTiming(self.period_ns / NS_PER_S, 0.25 * self.period_ns / NS_PER_S)
        self.controller = CircumnavigationController(scenario)
        self.last_range_m = math.nan
        """The range the controller measured at its last tick [m] (a fleet shares it)."""
        if scenario.ranging.radio:  # emulate the field's radio on the measured MoCap range
            seed = RunGenerators.from_seed(scenario.seed).ranging
            radio = RadioRanging(scenario.ranging, scenario.duration_ns, seed)
            self.controller.estimator.attach(RangeFeed(radio, emulate=True))
        self.geofence = Geofence(scenario)
        self.receiver: FrameReceiver | None = None
        self.robot: RobotClient | None = None
        self.link: RobotStream | None = None
        self.qtm: Any = None
        self.stop_sent = False
        self.interlock: str | None = None
        self.summary: dict[str, Any] | None = None
        self._qtm_lost: str | None = None
        self._disconnected = False
        self._connected = False
        self.body = -1  # index of the body in QTM's 6D data, known after connect
        self.target_body: int | None = None  # index of lab.target_body, when it is set
        self.interrupted_by: str | None = None  # set by a signal handler before it cancels

    def attach(self, sinks: Sequence[TraceSink], log: LabLog | None) -> None:
        """The run's sinks and replay log (before ``run``)."""
        self.sinks, self.log = list(sinks), log

    # -- connections -------------------------------------------------------------------------
    async def connect(self) -> None:
        """The connect phase: QTM (version, 6D parameters), robot (version, timeout). Each wait
        ends after ``connect_timeout_s``; any failure is a ``LabConnectError`` naming the peer
        (a robot already reached is sent the stop, and both connections are closed)."""
        if self._connected:
            return
        try:
            await self._connect()
        except BaseException:
            await self.safe_stop()
            raise

    async def _connect(self) -> None:
        require_loop_clock(self.clock)
        cfg = self.config
        timeout_s = cfg.connect_timeout_s
        qtm_at = f"QTM at {cfg.qtm_host}:{cfg.qtm_port}"
        xml = await self._qtm_parameters()
        try:
            self.body = body_index(xml, cfg.body)
            if cfg.target_body is not None:
                self.target_body = body_index(xml, cfg.target_body)
        except (LabError, ET.ParseError) as error:
            raise LabConnectError(f"{qtm_at}: {error}") from None
        robot_at = f"the robot at {cfg.robot_host}:{cfg.robot_port}"
        try:
            self.robot = await RobotClient.connect(cfg.robot_host, cfg.robot_port, timeout_s)
            version, name = await self.robot.version()
            robot_timeout_s = cfg.robot_timeout_s
            if robot_timeout_s is None:
                robot_timeout_s = max(0.25, 5 * self.period_ns / NS_PER_S)
            await self.robot.set_command_timeout(robot_timeout_s)
        except (OSError, asyncio.TimeoutError, TwinError, ValueError, IndexError) as error:
            raise LabConnectError(f"cannot use {robot_at}: {error}") from error
        self.timing.robot_timeout_s = robot_timeout_s
        self._connected = True
        LOG.info("lab: QTM %s:%d body %r (index %d); robot %s v%d at %s:%d, timeout %.3f s",
                 cfg.qtm_host, cfg.qtm_port, cfg.body, self.body, name, version,
                 cfg.robot_host, cfg.robot_port, robot_timeout_s)

    async def _qtm_parameters(self) -> str | bytes:
        """Connect to QTM (version handshake) and return its ``GetParameters 6D`` answer; a
        fleet's member runner reads the one shared connection's instead (``twin.lab.fleet``)."""
        cfg = self.config
        timeout_s = cfg.connect_timeout_s
        qtm_at = f"QTM at {cfg.qtm_host}:{cfg.qtm_port}"
        self.qtm = await within(qtm_rt.connect(cfg.qtm_host, cfg.qtm_port, timeout=timeout_s,
                                                on_disconnect=self.on_qtm_disconnect),
                                 timeout_s, qtm_at, "the version handshake")
        if self.qtm is None:
            raise LabConnectError(f"cannot connect to {qtm_at} (refused, unreachable, or not a "
                                  "QTM RT server)")
        return await within(self.qtm.get_parameters(["6d"]), timeout_s, qtm_at,
                             "GetParameters 6D")

    async def _stream(self) -> None:
        """The reply reader, the 6D stream, and the pre-flight: a valid frame of the body."""
        cfg = self.config
        self.link = (RecordingStream(self.robot, cfg.reply_timeout_s, self.log, self.clock)
                     if self.log else RobotStream(self.robot, cfg.reply_timeout_s, self.clock))
        self.link.start()
        self.receiver = FrameReceiver(self.body, self.clock, self.target_body)
        await within(self._start_frames(), cfg.connect_timeout_s,
                      f"QTM at {cfg.qtm_host}:{cfg.qtm_port}", "StreamFrames")
        try:
            await asyncio.wait_for(self.receiver.first_valid.wait(), cfg.preflight_timeout_s)
        except asyncio.TimeoutError as error:
            raise LabError(f"pre-flight: no valid frame of body {cfg.body!r} within "
                           f"{cfg.preflight_timeout_s} s") from error

    async def _start_frames(self) -> None:
        """``StreamFrames`` of 6D data into ``on_packet`` (a fleet member subscribes to the
        shared stream instead)."""
        await self.qtm.stream_frames(frames=self.config.stream, components=["6d"],
                                     on_packet=self.on_packet)

    def on_packet(self, packet: Any) -> None:
        """The receiver's frame, and with a log every frame of the body in ``frames.csv``."""
        receiver = self.receiver
        receiver.on_packet(packet)
        newest = receiver.newest
        if self.log is None or newest is None or newest.frame_number != packet.framenumber:
            return
        position, rotation = packet.get_6d()[1][receiver.body_index]
        self.log.frame(newest.arrival_ns, packet.framenumber, packet.timestamp,
                       tuple(position), tuple(rotation.matrix))
        if receiver.target_index is not None:
            self.log.target_frame(newest.arrival_ns, packet.framenumber, packet.timestamp,
                                  newest.target_x_m, newest.target_y_m)

    def on_qtm_disconnect(self, exc: object) -> None:
        self._qtm_lost = f"QTM connection lost ({exc})"

    async def stop_robot(self) -> None:
        """Send the stop command: on the open connection, else on a fresh one (blocking)."""
        if self.link is not None:
            self.stop_sent = await self.link.stop(self.config.connect_timeout_s)
        elif self.robot is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.robot.stop(), self.config.connect_timeout_s)
                self.stop_sent = True
        if not self.stop_sent:
            LOG.warning("lab: no stop reply on the open connection; sending one on a new one")
            self.stop_sent = await asyncio.get_running_loop().run_in_executor(
                None, send_stop_blocking, self.config.robot_host, self.config.robot_port)
        LOG.info("lab: stop command %s", "sent" if self.stop_sent else "FAILED")

    async def disconnect(self) -> None:
        await self._disconnect_qtm()
        if self.link is not None:
            await self.link.close()
        if self.robot is not None:
            await self.robot.close()

    async def _disconnect_qtm(self) -> None:
        """Stop the stream and close the QTM connection (a fleet closes its shared one)."""
        if self.qtm is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.qtm.stream_frames_stop(), 1.0)
            with contextlib.suppress(Exception):
                self.qtm.disconnect()

    # -- the loop ----------------------------------------------------------------------------
    async def _sleep_until(self, deadline_ns: int) -> None:
        await self.clock.sleep((deadline_ns - self.clock.now_ns()) / NS_PER_S)

    def deadlines_ns(self) -> np.ndarray:
        """Tick deadlines since t0 [ns]: the plain grid k T_c, or with ``schedule="scenario"``
        the offline run's own jittered ticks (same seed, same offsets)."""
        c = self.scenario.controller
        if self.config.schedule == "scenario":
            rng = RunGenerators.from_seed(self.scenario.seed).loop_jitter
            return tick_times_ns(self.scenario.duration_ns, c.period_ns,
                                 round(c.jitter_s * NS_PER_S), rng)
        return np.arange(0, self.scenario.duration_ns, c.period_ns, dtype=np.int64)

    async def _loop_start(self) -> int:
        """The loop's t0 [clock ns]: now (a fleet's members wait for each other and share one)."""
        return self.clock.now_ns()

    def _before_tick(self) -> None:
        """A hook just before each controller tick (a fleet member shares its neighbours)."""

    async def _loop(self) -> None:
        receiver, link = self.receiver, self.link
        deadlines = self.deadlines_ns().tolist()
        t0 = await self._loop_start()
        receiver.t0_ns = t0
        if self.log is not None:
            self.log.start(t0)
        k, slot, previous_s = 0, 0, math.nan
        while slot < len(deadlines):
            await self._sleep_until(t0 + deadlines[slot])
            now_ns = self.clock.now_ns() - t0
            self.timing.lateness_s.append((now_ns - deadlines[slot]) / NS_PER_S)
            slot += 1
            while slot < len(deadlines) and deadlines[slot] <= now_ns:  # never burst to catch up
                self.timing.skipped_ticks += 1
                slot += 1
            if self._qtm_lost:
                raise LabError(self._qtm_lost)
            link.check()
            frame = receiver.for_controller()
            self._before_tick()
            step = self.controller.tick(now_ns, frame)
            self.last_range_m = step.range_meas_m
            step, fence = self._interlocks(step)
            send_ns = self.clock.now_ns() - t0
            link.send(step.command.left_units, step.command.right_units)
            self.timing.command_sent(send_ns / NS_PER_S)
            if self.log is not None:
                self.log.tick(k, now_ns, frame, send_ns, step.command.left_units,
                              step.command.right_units)
            wheels = (from_speed_units(link.speeds[0]), from_speed_units(link.speeds[1]))
            self._row(k, now_ns, now_ns / NS_PER_S - previous_s, wheels, step)
            previous_s = now_ns / NS_PER_S
            k += 1
            if fence:
                self.interlock = fence
                raise LabError(fence)
        end_s = self.scenario.duration_ns / NS_PER_S
        self.timing.overrun_s = (self.clock.now_ns() - t0) / NS_PER_S - end_s

    def _interlocks(self, step: ControlStep) -> tuple[ControlStep, str | None]:
        fence = self.geofence.violation(self.receiver.last_valid)
        if fence:
            LOG.error("lab: %s: stopping", fence)
            return step._replace(command=STOP, turn_rate_radps=0.0), fence
        clamped = clamp_command(step.command, self.config.max_wheel_units)
        return (step if clamped is step.command else step._replace(command=clamped)), None

    def _row(self, k: int, now_ns: int, period_s: float, wheels: tuple[float, float],
             step: ControlStep) -> None:
        pose_frame = self.receiver.last_valid
        pose = (pose_frame.x_m, pose_frame.y_m, pose_frame.yaw_rad)
        self.writer.row(k, now_ns, period_s, pose, wheels, step)

    # -- the whole run -----------------------------------------------------------------------
    async def run(self) -> RunResult:
        """Connect (unless done), loop for the scenario's duration, stop, and summarise. Never
        skips the stop. A failure of the connect phase raises ``LabConnectError`` and writes
        nothing (no summary: the run never started)."""
        wall_start = self.clock.now()
        await self.connect()
        status, error = "ok", None
        opened: list[TraceSink] = []
        try:
            info = run_info(self.scenario)
            for sink in self.sinks:
                sink.open(info)
                opened.append(sink)
            self.writer.sinks = opened
            await self._stream()
            await self._loop()
        except asyncio.CancelledError:
            status, error = "error", f"interrupted ({self.interrupted_by or 'cancelled'})"
            self._event("error", error)
            await self.safe_stop()
            raise
        except Exception as exc:  # a lab run must always stop the robot and leave logs
            status, error = "error", str(exc) if isinstance(exc, TwinError) else (
                f"{type(exc).__name__}: {exc}")
            LOG.error("lab: %s", error)
            self._event("error", error)
        finally:
            await self.safe_stop()
            self._finish(opened, status, error, wall_start)
        return RunResult(self.trace, self.summary)

    async def safe_stop(self) -> None:
        if not self.stop_sent and self.robot is not None:  # no robot connection: never commanded
            await self.stop_robot()
        if not self._disconnected:
            self._disconnected = True
            await self.disconnect()

    def _event(self, kind: str, message: str) -> None:
        t_ns = self.writer.last_t_ns if self.trace.n else 0
        self.writer.add_event(Event(t_ns, kind, message, {}))

    def _finish(self, opened: list[TraceSink], status: str, error: str | None,
                wall_start_s: float) -> None:
        if self.summary is not None:
            return
        if self.log is not None:
            with contextlib.suppress(OSError):
                self.log.close()
        self.writer.sinks = opened
        self.writer.flush()
        receiver = self.receiver
        if self.link is not None:
            self.timing.rtt_s = list(self.link.rtt_s)
        timing = {"wall_s": self.clock.now() - wall_start_s, "mode": "lab"}
        summary = summarize(self.scenario, self.trace, status=status, error=error,
                            timing=timing, mocap_lost=receiver.lost if receiver else 0)
        degraded = self.timing.degradation()
        if status == "ok" and degraded:  # it ran, but not as the scenario says: exit non-zero
            summary["status"], summary["error"] = "degraded", "degraded: " + "; ".join(degraded)
        if self.trace.n == 0:  # no tick ran: nothing was measured, safe or not
            summary["safe"] = None
        summary["lab"] = lab_section(self.timing.report(), receiver, self.interlock,
                                     self.stop_sent, self.config)
        summary["lab"]["degraded"] = degraded
        self.summary = json_safe(summary)
        for sink in opened:
            with contextlib.suppress(Exception):
                sink.close(self.summary)


async def run_lab(scenario: Scenario, config: RunnerConfig, sinks: Sequence[TraceSink] = (),
                  clock: Clock = WALL) -> RunResult:
    """Run the lab loop once (see the module docstring) on ``clock``."""
    return await LabRunner(scenario, config, sinks, clock=clock).run()


async def within(awaitable: Any, timeout_s: float, peer: str, request: str) -> Any:
    """``await awaitable`` (``peer``'s answer to ``request``) for at most ``timeout_s`` [s];
    ``LabConnectError`` naming both when it does not come or is an error packet."""
    try:
        return await asyncio.wait_for(awaitable, timeout_s)
    except asyncio.TimeoutError:
        raise LabConnectError(f"{peer}: no answer to {request} within {timeout_s:g} s") from None
    except qtm_rt.QRTCommandException as error:
        raise LabConnectError(f"{peer}: {request} refused: {error}") from None
