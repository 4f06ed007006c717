"""``twin serve``: the twin's Plant paced to a clock behind the QTM and robot servers.

The Plant of ``loop`` (MuJoCo physics + command link + simulated MoCap) runs on the server's
asyncio loop. Simulation time t [ns] is wall time since the start (the first non-zero wheel
command, or at once with ``start="now"``). Until the start, QTM clients receive frames of the
robot standing at its initial pose (so a lab runner's pre-flight check sees the body); from the
start on, MoCap frame n is captured at n T_m and published to
the QTM clients at its arrival time n T_m + latency, with the scenario's noise and occlusion (an
occluded frame goes out as NaN body). A wheel command received at wall time t enters the Plant's
command link at t, so it takes effect ``link.latency_s`` later, exactly as in offline runs.
The target is streamed as a second 6D body (``target_body``; always for a moving ``[target]``,
named ``"target"`` unless told otherwise): a still one exactly at H, a moving one at
``target_path(scenario)`` at each frame's capture instant with the 6D pose noise of its own
stream (``TARGET_NOISE_STREAM``; x, y, yaw, z, tilt; yaw 0 = the post's +x along the world's).
The true pose at every frame's capture instant is kept as ground truth (``truth.csv``, one row
per published frame, on request). "Wall time" is the injected clock's (the monotonic wall
clock in ``twin serve``; a ``VirtualClock`` when a test or an in-process dry-run drives it).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import heapq
import json
import logging
import math
import random
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.clock import WALL, Clock, require_loop_clock
from twin.errors import ScenarioError, SimulationDivergedError
from twin.lab.robot_protocol import DEFAULT_ROBOT_PORT
from twin.qtm import protocol as qp
from twin.qtm.config import DEFAULT_SAVE_DIR
from twin.qtm.discovery import DISCOVERY_PORT, DiscoveryResponder, default_info
from twin.qtm.params import CAMERA_COUNT
from twin.qtm.pose_noise import TARGET_NOISE_STREAM, PoseNoise, noisy_body, target_body
from twin.qtm.server import DEFAULT_QTM_PORT, MarkerNoise, QtmServer, QtmServerConfig
from twin.robot.drive import from_speed_units
from twin.robot.dspic import PERIOD_S, DsPicSpeedCounter
from twin.robot.mocap import MocapFrame
from twin.scenario import Scenario
from twin.scenario.streams import RunGenerators
from twin.scenario.target_motion import target_path
from twin.sim.plant import Plant
from twin.standin.robot_server import RobotServerConfig, make_robot_server
from twin.standin.truth import write_truth
from twin.units import NS_PER_S

LOG = logging.getLogger("twin.standin.serve")

BODY_HEIGHT_M = 0.058
"""z of the robot's rigid-body origin reported to QTM clients [m] (top of the 58 mm shell)."""
FLEET_TRUTH_DIR = "robots"
"""Where a fleet's per-robot truth goes, beside serve.json: ``robots/<name>/truth.csv``."""
DEFAULT_TARGET_BODY = "target"
"""Name of the target's body when the target moves and no ``target_body`` is given."""



@dataclass(frozen=True)
class ServeConfig:
    """How ``twin serve`` exposes the twin.

    host: bind address of both servers (loopback unless told otherwise).
    qtm_port, robot_port: TCP ports; 0 picks free ones.
    body: rigid-body name of the robot; target_body: name of a tracked target body (None: the
      target is not tracked and only the robot is streamed, unless it moves: then it is
      streamed as ``"target"``, ``DEFAULT_TARGET_BODY``).
    start: ``"command"`` (the clock starts at the first non-zero wheel command) or ``"now"``.
    linger_s: how long both servers stay up after the scenario ended [s].
    robot_timeout_ms: initial on-robot command timeout [ms] (clients set theirs with ``T``).
    wait_for_trigger: QTM ``Start`` waits for ``Trig``; save_dir: where ``Save`` writes (None:
      ``logs/qtm_saves``, never the working directory).
    robot_server: ``"python"`` or ``"c"`` (the robot's own C server, ``robot/``, on a shim).
    discovery_port: UDP port of QTM's discovery responder on ``host`` (None: off; 0: any).
    """

    host: str = "127.0.0.1"
    qtm_port: int = DEFAULT_QTM_PORT
    robot_port: int = DEFAULT_ROBOT_PORT
    body: str = "khepera"
    target_body: str | None = None
    start: str = "command"
    linger_s: float = 2.0
    robot_timeout_ms: int = 1000
    wait_for_trigger: bool = False
    save_dir: Path | None = None
    robot_server: str = "python"
    discovery_port: int | None = DISCOVERY_PORT


def dspic_phase_s(seed: int) -> float:
    """The stand-in dsPic's latch phase [s]: uniform in [0, 10 ms), from the scenario's seed
    (the real one's is its own clock's, unknown to the PC)."""
    return random.Random(f"dspic-{seed}").uniform(0.0, 0.999 * PERIOD_S)


class PlantView:
    """One robot's ``Plant`` seen as a fleet of one (the API ``TwinServer`` drives): robot i's
    pose and rim speeds, its command link, a frame's bodies in robot order."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.period_ns = plant.mocap.period_ns
        self.latency_ns = plant.mocap.latency_ns

    @property
    def now_ns(self) -> int:
        return self.plant.now_ns

    def pose(self, i: int) -> tuple[float, float, float]:
        return self.plant.physics.pose()

    def wheel_speeds(self, i: int) -> tuple[float, float]:
        return self.plant.physics.wheel_speeds()

    def send(self, i: int, t_ns: int, left_mps: float, right_mps: float) -> int:
        return self.plant.send_wheel_speeds(t_ns, left_mps, right_mps)

    def advance_to(self, t_ns: int) -> None:
        self.plant.advance_to(t_ns)

    def advance_near(self, t_ns: int) -> None:
        self.plant.advance_near(t_ns)

    def take(self, n: int) -> tuple[MocapFrame, ...] | None:
        frame = self.plant.take_frame(n)
        return None if frame is None else (frame,)


class FleetPlantView(PlantView):
    """``twin.sim.fleet_plant.FleetPlant`` (every robot in one MuJoCo scene, one MoCap grid)
    behind the same API."""

    def __init__(self, plant: Any) -> None:  # a FleetPlant
        self.plant = plant
        self.period_ns = plant.mocap_period_ns
        self.latency_ns = plant.mocap_latency_ns

    def pose(self, i: int) -> tuple[float, float, float]:
        return self.plant.physics.robot(i).pose()

    def wheel_speeds(self, i: int) -> tuple[float, float]:
        return self.plant.physics.robot(i).wheel_speeds()

    def send(self, i: int, t_ns: int, left_mps: float, right_mps: float) -> int:
        return self.plant.send_wheel_speeds(i, t_ns, left_mps, right_mps)

    def take(self, n: int) -> tuple[MocapFrame, ...] | None:
        frame = self.plant.take_frame(n)
        return None if frame is None else tuple(frame.bodies)


class RobotSide:
    """One robot behind ``twin serve``: its member name, QTM body, robot endpoint, 6D pose
    noise and dsPic (both from its own seed), the last command and its ground truth."""

    def __init__(self, index: int, name: str, body: str, seed: int, mocap: Any) -> None:
        self.index, self.name, self.body, self.seed = index, name, body, seed
        self.server: Any = None
        self.pose_noise = PoseNoise(mocap.position_noise_m, mocap.yaw_noise_rad, mocap.z_noise_m,
                                    mocap.tilt_noise_rad, seed)
        self.dspic = DsPicSpeedCounter(dspic_phase_s(seed))
        """The robot's E register (pulses per 10 ms), fed the rim speeds as the plant advances;
        its latch phase, the dsPic's own clock, drawn from the seed."""
        self.truth: list[tuple[float, ...]] = []
        self.commanded_units = (0, 0)
        self.commands = 0


def fleet_robot_ports(base_port: int, count: int) -> list[int]:
    """The robot endpoints' ports of a fleet: ``base_port + i`` for robot i (0: all free)."""
    return [base_port + i if base_port else 0 for i in range(count)]


class TwinServer:
    """The twin behind real sockets; ``await start()``, ``await run()``, ``await close()``;
    paced to ``clock``.

    A fleet scenario (``scenario.fleet``) is served as every robot in one ``FleetPlant``: each
    robot's 6D body named as its member (``config.body`` is then unused), one robot endpoint per
    robot on ``config.robot_port + i`` (all free ones with 0), truth per robot."""

    def __init__(self, scenario: Scenario, config: ServeConfig | None = None,
                 clock: Clock = WALL) -> None:
        self.scenario = scenario
        self.clock = clock
        self.config = config or ServeConfig()
        if self.config.start not in ("command", "now"):
            raise ScenarioError("serve.start", self.config.start, "must be 'command' or 'now'")
        mocap = scenario.mocap
        if scenario.fleet is None:
            self.plant: Any = Plant(scenario, RunGenerators.from_seed(scenario.seed))
            self.view = PlantView(self.plant)
            self.target = target_path(scenario)
            self.sides = [RobotSide(0, self.config.body, self.config.body, scenario.seed, mocap)]
            ports = [self.config.robot_port]
        else:
            from twin.sim.fleet_plant import FleetPlant

            self.plant = FleetPlant(scenario)
            self.view = FleetPlantView(self.plant)
            self.target = self.plant.target
            self.sides = [RobotSide(i, m.name, m.name, m.scenario.seed, mocap)
                          for i, m in enumerate(scenario.fleet.members)]
            ports = fleet_robot_ports(self.config.robot_port, len(self.sides))
        self.target_body = self.config.target_body or (
            DEFAULT_TARGET_BODY if self.target.moving else None)
        names = tuple(side.body for side in self.sides) + (
            (self.target_body,) if self.target_body else ())
        if len(set(names)) != len(names):
            raise ScenarioError("serve.target_body", self.target_body,
                                f"must differ from the robots' bodies ({', '.join(names[:-1])})")
        self.qtm = QtmServer(QtmServerConfig(
            host=self.config.host, port=self.config.qtm_port, body_names=names,
            frequency_hz=scenario.mocap.rate_hz, capture_time_s=scenario.duration_s,
            wait_for_trigger=self.config.wait_for_trigger, scenario_name=scenario.name,
            save_dir=self.config.save_dir or DEFAULT_SAVE_DIR,
            marker_noise=MarkerNoise(seed=scenario.seed),
        ), on_start=self._start_clock, clock=clock)  # a capture or RT from file starts the clock
        for side, port in zip(self.sides, ports, strict=True):
            side.server = make_robot_server(
                self.config.robot_server, functools.partial(self._on_speeds, side),
                functools.partial(self._read_speeds, side), RobotServerConfig(
                    host=self.config.host, port=port, timeout_ms=self.config.robot_timeout_ms,
                ), clock)
        self.target_noise = PoseNoise(mocap.position_noise_m, mocap.yaw_noise_rad,
                                      mocap.z_noise_m, mocap.tilt_noise_rad, scenario.seed,
                                      TARGET_NOISE_STREAM)
        self.discovery: DiscoveryResponder | None = None
        self.error: str | None = None
        self.finished = asyncio.Event()
        self._started = asyncio.Event()
        self._t0: float | None = None
        self._origin = 0.0
        self._pre_frames = 0
        self._ended = False

    @property
    def robot(self) -> Any:
        """The (first) robot's endpoint server."""
        return self.sides[0].server

    @property
    def truth(self) -> list[tuple[float, ...]]:
        """The (first) robot's ground truth rows (``TRUTH_COLUMNS``)."""
        return self.sides[0].truth

    @property
    def commands(self) -> int:
        """Wheel commands received, all robots."""
        return sum(side.commands for side in self.sides)

    # -- lifecycle ---------------------------------------------------------------------------
    async def start(self) -> None:
        """Bind both servers; the clock starts now or at the first wheel command."""
        require_loop_clock(self.clock)
        self._origin = self.clock.now()
        await self.qtm.start()
        for side in self.sides:
            await side.server.start()
        await self._start_discovery()
        if self.config.start == "now":
            self._start_clock()

    @property
    def qtm_port(self) -> int:
        return self.qtm.port

    @property
    def robot_port(self) -> int:
        """The (first) robot's endpoint port."""
        return self.robot.port

    @property
    def robot_ports(self) -> dict[str, int]:
        """Each robot's endpoint port, by its name (one entry, ``config.body``, for one robot)."""
        return {side.name: side.server.port for side in self.sides}

    async def run(self) -> None:
        """Wait for the start, play the scenario in real time, linger, return."""
        await self._idle()
        try:
            await self._play()
        except SimulationDivergedError as error:
            self.error = str(error)
            LOG.error("serve: %s", error)
        finally:
            self._ended = True
            self.qtm.finish()
            self.finished.set()
        LOG.info("serve: scenario over after %.2f s of wall time; lingering %.1f s",
                 self.wall_elapsed_s(), self.config.linger_s)
        await self.clock.sleep(self.config.linger_s)

    async def _start_discovery(self) -> None:
        """QTM's discovery responder; a port already taken (another QTM) only costs a warning."""
        if self.config.discovery_port is None:
            return
        responder = DiscoveryResponder(self.config.host, default_info(self.qtm.port, CAMERA_COUNT),
                                       self.config.discovery_port)
        try:
            await responder.start()
        except OSError as error:
            LOG.warning("serve: no QTM discovery on %s:%d: %s", self.config.host,
                        self.config.discovery_port, error.strerror or error)
            return
        self.discovery = responder

    async def close(self) -> None:
        if self.discovery is not None:
            self.discovery.close()
        for side in self.sides:
            await side.server.close()
        await self.qtm.close()

    # -- the clock ---------------------------------------------------------------------------
    def _start_clock(self) -> None:
        if self._t0 is None:
            self._t0 = self.clock.now()
            self._started.set()
            LOG.info("serve: clock started (%s)", self.config.start)

    async def _idle(self) -> None:
        """Until the start: the robot at rest at its initial pose, frame k at origin + k T_m."""
        view = self.view
        poses = [view.pose(side.index) for side in self.sides]
        period_s = view.period_ns / NS_PER_S
        while not self._started.is_set():
            self._pre_frames += 1
            robots = tuple(noisy_body(x, y, BODY_HEIGHT_M, yaw, side.pose_noise,
                                      self._pre_frames, planar=True)
                           for side, (x, y, yaw) in zip(self.sides, poses, strict=True))
            bodies = self._bodies(robots, 0, self._pre_frames)
            stamp_us = round((self._pre_frames - 1) * period_s * 1e6)
            self.qtm.publish(qp.QtmFrame(stamp_us, self._pre_frames, bodies))
            delay = self._origin + self._pre_frames * period_s - self.clock.now()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._started.wait(), max(delay, 0.0))

    def wall_elapsed_s(self) -> float:
        """Wall time since the clock started [s] (0 before)."""
        if self._t0 is None:
            return 0.0
        return self.clock.now() - self._t0

    def now_ns(self) -> int:
        """Simulation time = wall time since the start [ns]."""
        return round(self.wall_elapsed_s() * NS_PER_S)

    async def _sleep_until(self, t_ns: int) -> float:
        """Sleep until simulation time ``t_ns``; return how late we woke [s]."""
        target = self._t0 + t_ns / NS_PER_S
        await self.clock.sleep_until(target)
        return max(0.0, self.clock.now() - target)

    def _events(self) -> Iterator[tuple[int, int, int]]:
        """(t_ns, kind, n) in time order, lazily: kind 0 = capture of frame n, 1 = its arrival."""
        view = self.view
        frames = range(self.scenario.duration_ns // view.period_ns + 1)
        captures = ((n * view.period_ns, 0, n) for n in frames)
        arrivals = ((n * view.period_ns + view.latency_ns, 1, n) for n in frames)
        return heapq.merge(captures, arrivals)

    async def _play(self) -> None:
        """Capture (record the true pose) and publish (at arrival) every frame on the wall clock."""
        view = self.view
        captured: dict[int, list[tuple[float, ...]]] = {}
        for t_ns, kind, n in self._events():
            late_s = await self._sleep_until(t_ns)
            view.advance_to(t_ns)
            if kind == 0:
                captured[n] = [self._truth_row(side, t_ns) for side in self.sides]
                continue
            frames = view.take(n)
            if frames is None:  # cannot happen with capture=None; keep the stream regular
                continue
            self.qtm.publish(self._qtm_frame(frames))
            for side, row, frame in zip(self.sides, captured.pop(n), frames, strict=True):
                side.truth.append((*row, float(not frame.valid), late_s))

    def _bodies(self, robots: tuple[qp.Body6D, ...], capture_ns: int, number: int
                ) -> tuple[qp.Body6D, ...]:
        """The robots' bodies, then the target's (when streamed) at the capture instant."""
        if not self.target_body:
            return robots
        return (*robots, self.target_body6d(capture_ns, number))

    def target_body6d(self, capture_ns: int, number: int) -> qp.Body6D:
        """The target's 6D body of frame ``number`` captured at ``capture_ns`` [ns]."""
        return target_body(self.target, self.target_noise, capture_ns, number)

    def _qtm_frame(self, frames: tuple[MocapFrame, ...]) -> qp.QtmFrame:
        """Frame n (every robot's, in robot order) as QTM sends it: numbers continue after the
        pre-start frames; timestamps count from the server start [us]."""
        first = frames[0]
        number = self._pre_frames + 1 + first.frame_number
        robots = tuple(
            noisy_body(frame.x_m, frame.y_m, BODY_HEIGHT_M, frame.yaw_rad, side.pose_noise,
                       number, planar=False) if frame.valid else qp.occluded_body()
            for side, frame in zip(self.sides, frames, strict=True))
        stamp_us = round((self._t0 - self._origin) * 1e6) + first.capture_ns // 1000
        return qp.QtmFrame(stamp_us, number, self._bodies(robots, first.capture_ns, number))

    def _truth_row(self, side: RobotSide, t_ns: int) -> tuple[float, ...]:
        """True state of a robot at a capture instant: t, pose, range, rim speeds, commanded
        units."""
        x, y, yaw = self.view.pose(side.index)
        left, right = self.view.wheel_speeds(side.index)
        side.dspic.observe(t_ns / NS_PER_S, left, right)
        hx, hy = self.target.position(t_ns / NS_PER_S)
        return (t_ns / NS_PER_S, x, y, yaw, math.hypot(x - hx, y - hy), left,
                right, *side.commanded_units)

    # -- robot endpoint callbacks (on the loop thread) ---------------------------------------
    def _on_speeds(self, side: RobotSide, left_units: int, right_units: int) -> None:
        if self._ended:
            return
        if self._t0 is None:
            if left_units == 0 and right_units == 0:
                return  # a stop before the start changes nothing
            self._start_clock()
        side.commands += 1
        side.commanded_units = (left_units, right_units)
        t_ns = max(self.now_ns(), self.view.now_ns)
        self.view.send(side.index, t_ns, from_speed_units(left_units),
                       from_speed_units(right_units))

    def _read_speeds(self, side: RobotSide) -> tuple[int, int]:
        if self._t0 is not None and not self._ended:  # E reads the wheels as they are now
            self.view.advance_near(self.now_ns())
        now_s = self.view.now_ns / NS_PER_S
        side.dspic.observe(now_s, *self.view.wheel_speeds(side.index))
        return side.dspic.read(now_s)  # the dsPic's pulse count over its last 10 ms

    # -- results ------------------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        """Figures of the served run: frames, publishing lateness, commands, closest approach
        (a fleet: ``robots`` gives each robot's endpoint, commands and closest approach, the top
        ``min_range_true_m`` is the closest of any robot)."""
        late = [row[-1] for row in self.truth]
        ranges = [row[4] for side in self.sides for row in side.truth]
        report = {
            "scenario": self.scenario.name,
            "frames_published": len(self.truth),
            "frames_lost": int(sum(row[9] for row in self.truth)),
            "publish_late_mean_s": sum(late) / len(late) if late else None,
            "publish_late_max_s": max(late) if late else None,
            "wheel_commands": self.commands,
            "robot_timeouts": sum(side.server.timeouts for side in self.sides),
            "qtm_clients_accepted": self.qtm.stats.accepted,
            "qtm_frames_dropped": self.qtm.stats.frames_dropped,
            "min_range_true_m": min(ranges) if ranges else None,
            "error": self.error,
        }
        if self.scenario.fleet is not None:
            report["frames_lost"] = {side.name: int(sum(row[9] for row in side.truth))
                                     for side in self.sides}
            report["robots"] = {side.name: self._side_report(side) for side in self.sides}
        return report

    def _side_report(self, side: RobotSide) -> dict[str, Any]:
        ranges = [row[4] for row in side.truth]
        return {"host": self.config.host, "port": side.server.port, "body": side.body,
                "wheel_commands": side.commands, "robot_timeouts": side.server.timeouts,
                "frames_lost": int(sum(row[9] for row in side.truth)),
                "min_range_true_m": min(ranges) if ranges else None}

    def write_truth(self, path: str | Path) -> Path:
        """Write the ground truth (one row per published frame) and ``serve.json`` beside it;
        a fleet writes each robot's as ``robots/<name>/<path's name>`` beside ``path``."""
        path = Path(path)
        if self.scenario.fleet is None:
            return write_truth(path, self.truth, self.report())
        for side in self.sides:
            write_truth(path.parent / FLEET_TRUTH_DIR / side.name / path.name, side.truth, None)
        (path.parent / "serve.json").write_text(json.dumps(self.report(), indent=2) + "\n")
        return path


async def serve(scenario: Scenario, config: ServeConfig, truth_path: Path | None = None,
                ready: Any = None, clock: Clock = WALL) -> dict[str, Any]:
    """Run ``twin serve`` to the end on ``clock``; ``ready(server)`` is called once both ports
    are bound."""
    server = TwinServer(scenario, config, clock)
    await server.start()
    try:
        if ready is not None:
            ready(server)
        await server.run()
    finally:
        with contextlib.suppress(Exception):
            await server.close()
        if truth_path is not None:
            server.write_truth(truth_path)
    return server.report()
