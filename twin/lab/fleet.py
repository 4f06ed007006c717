"""Several robots from one lab process: one QTM connection, one controller loop per robot.

A fleet scenario (``Scenario.fleet``, docs/fleet.md) is run as N ``LabRunner``s - the
single-robot runner, unchanged - each on its member's own scenario (its law, estimator, seed and
tick schedule), its own robot endpoint and ``RobotStream``, its own QTM body. What they share:

- one QTM connection (``SharedQtm``): one ``GetParameters 6D`` (each member finds its body and
  the target's in it), one ``StreamFrames``; every packet goes to every member's
  ``FrameReceiver`` (and its lab log);
- one start: every member waits (``StartGate``) until all have seen their body (the pre-flight)
  and then all loops start at the same t0 on the injected clock, each on its own deadlines
  (asyncio tasks on one loop, as the single runner);
- the measured robot-to-robot distances: at every packet after t0, the centre distance of each
  pair of bodies both tracked in it (``fleet.csv``, ``summary.json`` ``fleet``).

Interlocks are per robot. A geofence trip stops THAT robot (its run ends, its summary names the
fence) and the others go on. Any other error of one robot (its link lost or refusing, no reply,
its pre-flight failing, QTM lost) stops ALL robots - the safe choice when one robot is no
longer under control - and each other robot's summary says which robot stopped it. Ctrl-C or
SIGTERM stops all.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import qtm_rt

from twin.clock import WALL, Clock
from twin.errors import ScenarioError
from twin.lab.frames import body_xy
from twin.lab.lab_summary import json_safe
from twin.lab.runner import LabConnectError, LabRunner, refuse_offline_only, within
from twin.lab.runner_config import RunnerConfig
from twin.law.record import Neighbour
from twin.scenario import Scenario
from twin.trace.channel import RobotChannel
from twin.trace.columns import PAIRS, TraceBlock, TraceSink, pair_column
from twin.trace.run import fleet_run_info
from twin.trace.sinks import close_all
from twin.units import NS_PER_S

LOG = logging.getLogger("twin.lab.fleet")

ROBOTS_DIR = "robots"
"""Sub-folder of a fleet's run folder holding one folder per robot (``robots/<name>/``)."""
FLEET_CSV = "fleet.csv"
"""The measured pair distances of a fleet lab run, one row per QTM packet after t0."""
STOP_POLICY = ("a geofence trip stops that robot only; any other error of one robot stops all "
               "robots")
"""What one robot's failure does to the others (in summary.json ``lab.stop_policy``)."""

__all__ = ["FLEET_CSV", "ROBOTS_DIR", "STOP_POLICY", "FleetLabRunner", "FleetRobot",
           "member_configs"]


@dataclass(frozen=True)
class FleetRobot:
    """Where one member's robot is: its command endpoint and its QTM body name.

    name: the member's name (``[[robots]] name``); host, port: its robot endpoint;
    body: its rigid-body name in QTM (the member's name unless ``--body NAME=QTMNAME``)."""

    name: str
    host: str
    port: int
    body: str


def member_configs(scenario: Scenario, base: RunnerConfig, robots: Mapping[str, tuple[str, int]],
                   bodies: Mapping[str, str] | None = None) -> dict[str, RunnerConfig]:
    """One ``RunnerConfig`` per member of ``scenario.fleet``, in robot order: ``base`` (QTM,
    target body, clamp, timeouts, schedule) with the member's robot endpoint and body.

    robots: name -> (host, port), exactly the scenario's names; bodies: name -> QTM body
    (default: the name). ``ScenarioError`` (field ``--robot`` / ``--body``) for a missing or an
    extra name, or two members on one body, before anything connects."""
    if scenario.fleet is None:
        raise ScenarioError("--robot", ",".join(robots), "needs a fleet scenario ([[robots]])")
    names = scenario.fleet.names
    bodies = dict(bodies or {})
    for option, given in (("--robot", robots), ("--body", bodies)):
        extra = [n for n in given if n not in names]
        if extra:
            raise ScenarioError(option, extra[0], f"is not a robot of the scenario "
                                f"(robots: {', '.join(names)})")
    missing = [n for n in names if n not in robots]
    if missing:
        raise ScenarioError("--robot", missing[0], "has no endpoint: give --robot "
                            f"{missing[0]}=HOST[:PORT] for every robot ({', '.join(names)})")
    chosen = [bodies.get(n, n) for n in names]
    for name, body in zip(names, chosen, strict=True):
        if chosen.count(body) > 1 or body == base.target_body:
            raise ScenarioError("--body", f"{name}={body}", "must name a QTM body of its own "
                                "(another robot or the target has it)")
    return {n: replace(base, robot_host=robots[n][0], robot_port=robots[n][1], body=b)
            for n, b in zip(names, chosen, strict=True)}


class StartGate:
    """The common t0 of N loops: ``await arrive()`` returns once all N arrived, the same t0
    [clock ns] (the clock's time when the last one arrived) for each."""

    def __init__(self, count: int, clock: Clock) -> None:
        self.count, self.clock = count, clock
        self.arrived = 0
        self.t0_ns: int | None = None
        self._open = asyncio.Event()

    async def arrive(self) -> int:
        self.arrived += 1
        if self.arrived >= self.count:
            self.t0_ns = self.clock.now_ns()
            self._open.set()
        await self._open.wait()
        return self.t0_ns


class SharedQtm:
    """One QTM connection for every member: connect and ``GetParameters 6D`` once, one
    ``StreamFrames`` whose packets go to every subscriber, and the measured pair distances."""

    def __init__(self, config: RunnerConfig, names: Sequence[str], clock: Clock) -> None:
        self.config, self.names, self.clock = config, tuple(names), clock
        self.connection: Any = None
        self.xml: str | bytes | None = None
        self.members: list[LabRunner] = []
        self.body_indices: list[int] = []
        self.gate = StartGate(len(self.names), clock)
        self._lock = asyncio.Lock()
        self._streaming = False
        self.distances = PairDistances(self.names)

    async def parameters(self, runner: LabRunner) -> str | bytes:
        """The 6D parameters (connecting the first time); ``runner`` hears of a lost QTM."""
        async with self._lock:
            if self.xml is None:
                cfg = self.config
                timeout_s = cfg.connect_timeout_s
                qtm_at = f"QTM at {cfg.qtm_host}:{cfg.qtm_port}"
                self.connection = await within(
                    qtm_rt.connect(cfg.qtm_host, cfg.qtm_port, timeout=timeout_s,
                                   on_disconnect=self._on_disconnect),
                    timeout_s, qtm_at, "the version handshake")
                if self.connection is None:
                    raise LabConnectError(f"cannot connect to {qtm_at} (refused, unreachable, "
                                          "or not a QTM RT server)")
                self.xml = await within(self.connection.get_parameters(["6d"]), timeout_s,
                                         qtm_at, "GetParameters 6D")
        self.members.append(runner)
        return self.xml

    async def subscribe(self) -> None:
        """Start the one stream (the first member to ask); later members share it."""
        async with self._lock:
            if not self._streaming:
                self.body_indices = [m.body for m in self.members]
                await self.connection.stream_frames(frames=self.config.stream,
                                                    components=["6d"], on_packet=self._packet)
                self._streaming = True

    def _packet(self, packet: Any) -> None:
        for member in self.members:
            if member.receiver is not None:
                member.on_packet(packet)
        t0 = self.gate.t0_ns
        got = packet.get_6d()
        if t0 is None or got is None:
            return
        points = [body_xy(got[1], i) for i in self.body_indices]
        self.distances.add((self.clock.now_ns() - t0) / NS_PER_S, points)

    def _on_disconnect(self, exc: object) -> None:
        for member in self.members:
            member.on_qtm_disconnect(exc)

    async def close(self) -> None:
        if self.connection is None:
            return
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self.connection.stream_frames_stop(), 1.0)
        with contextlib.suppress(Exception):
            self.connection.disconnect()
        self.connection = None


class PairDistances:
    """Centre distances [m] of every pair of robots in each measured frame (pairs where both
    bodies are tracked; NaN otherwise), and their minimum."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self.pairs = list(itertools.combinations(range(len(self.names)), 2))
        self.rows: list[tuple[float, ...]] = []
        self.min_m = math.inf
        self.min_pair: tuple[str, str] | None = None
        self.min_time_s: float | None = None

    def add(self, t_s: float, points: Sequence[tuple[float, float]]) -> None:
        """A frame at ``t_s`` [s since t0] with each robot's measured (x, y) [m] (NaN: lost)."""
        row = [math.dist(points[i], points[j]) for i, j in self.pairs]
        finite = [d for d in row if math.isfinite(d)]
        for (i, j), d in zip(self.pairs, row, strict=True):
            if math.isfinite(d) and d < self.min_m:
                self.min_m, self.min_pair, self.min_time_s = d, (self.names[i],
                                                                 self.names[j]), t_s
        self.rows.append((t_s, min(finite) if finite else math.nan, *row))

    def columns(self) -> tuple[str, ...]:
        return ("t_s", "min_distance_m", *(f"distance_{self.names[i]}__{self.names[j]}_m"
                                           for i, j in self.pairs))

    def block(self) -> TraceBlock:
        """Every row as a recording's pair block (``TraceBlock.robot = PAIRS``: ``t_ns``,
        ``t_s``, ``min_distance_m``, then one column a pair; NaN where a body was not tracked)."""
        n = len(self.rows)
        table = np.array(self.rows, dtype=np.float64).reshape(n, 2 + len(self.pairs))
        columns = {"t_ns": np.rint(table[:, 0] * NS_PER_S).astype(np.int64),
                   "t_s": table[:, 0], "min_distance_m": table[:, 1]}
        for c, (i, j) in enumerate(self.pairs):
            columns[pair_column(self.names[i], self.names[j])] = table[:, 2 + c]
        return TraceBlock(0, n, columns, (), robot=PAIRS)

    def write(self, path: Path) -> None:
        """``fleet.csv`` in the offline run's format (``twin.recording.fleet_csv``): ``t_ns``
        [ns since t0], ``t_s``, ``min_distance_m``, one column a pair; ``nan`` where a body was
        not tracked."""
        keys = ("t_ns", *self.columns())
        with path.open("w", encoding="utf-8", newline="\n") as handle:
            handle.write(",".join(keys) + "\n")
            for row in self.rows:
                t_ns = round(row[0] * NS_PER_S)
                handle.write(f"{t_ns}," + ",".join(f"{v:.17g}" for v in row) + "\n")

    def section(self, contact_distance_m: float) -> dict[str, Any]:
        """The ``fleet`` section: minimum measured distance, its pair and time, contact."""
        found = math.isfinite(self.min_m)
        contact = next((row[0] for row in self.rows
                        if math.isfinite(row[1]) and row[1] < contact_distance_m), None)
        return {
            "robots": list(self.names),
            "min_robot_distance_m": self.min_m if found else None,
            "closest_pair": list(self.min_pair) if self.min_pair else None,
            "closest_time_s": self.min_time_s,
            "contact_distance_m": contact_distance_m,
            "touched": (contact is not None) if found else None,
            "contact_time_s": contact,
            "distance_source": "MoCap (the measured bodies, every QTM frame after t0)",
            "frames": len(self.rows),
        }


class MemberRunner(LabRunner):
    """A ``LabRunner`` of one fleet member: the fleet's QTM connection and start, its own
    robot, loop, interlocks, trace and log."""

    def __init__(self, name: str, scenario: Scenario, config: RunnerConfig, shared: SharedQtm,
                 clock: Clock) -> None:
        super().__init__(scenario, config, clock=clock)
        self.name = name
        self.shared = shared
        self.peers: list[MemberRunner] = []
        """The other members whose bodies and ranges this robot's law reads (``[fleet]
        neighbour_ranges``); empty otherwise."""

    async def _qtm_parameters(self) -> str | bytes:
        return await self.shared.parameters(self)

    async def _start_frames(self) -> None:
        await self.shared.subscribe()

    async def _loop_start(self) -> int:
        return await self.shared.gate.arrive()

    async def _disconnect_qtm(self) -> None:
        return None  # the fleet closes the shared connection

    def _before_tick(self) -> None:
        if self.peers:
            self.controller.neighbours = tuple(self.neighbour(peer) for peer in self.peers)

    def neighbour(self, peer: MemberRunner) -> Neighbour:
        """``peer`` as this robot's law sees it (``[fleet] neighbour_ranges``): the centre
        distance between the two bodies' newest valid QTM frames (the stream is one, so they
        are the same frame unless one body is occluded), the peer's last measured range, and
        the older frame's capture stamp (QTM's clock) [s]."""
        mine, theirs = self.receiver.last_valid, peer.receiver.last_valid
        if mine is None or theirs is None:
            return Neighbour(peer.name, math.nan, peer.last_range_m, math.nan)
        distance = math.hypot(mine.x_m - theirs.x_m, mine.y_m - theirs.y_m)
        stamp = min(mine.capture_ns, theirs.capture_ns) / NS_PER_S
        return Neighbour(peer.name, distance, peer.last_range_m, stamp)


class FleetLabRunner:
    """A fleet's lab run: ``await connect()`` (every member; a failure stops the robots already
    reached and raises ``LabConnectError``, nothing written), ``attach(folder)``, ``await
    run()`` -> the fleet summary (also each member's ``summary``)."""

    def __init__(self, scenario: Scenario, configs: Mapping[str, RunnerConfig],
                 clock: Clock = WALL) -> None:
        if scenario.fleet is None:
            raise ScenarioError("robots", None, "FleetLabRunner needs a fleet scenario")
        refuse_offline_only(scenario)
        self.scenario, self.clock = scenario, clock
        first = next(iter(configs.values()))
        self.shared = SharedQtm(first, scenario.fleet.names, clock)
        self.members = [MemberRunner(m.name, m.scenario, configs[m.name], self.shared, clock)
                        for m in scenario.fleet.members]
        if scenario.fleet.neighbour_ranges:  # one process: every loop sees the others
            for member in self.members:
                member.peers = [other for other in self.members if other is not member]
        self.summary: dict[str, Any] | None = None
        self.out_dir: Path | None = None
        self.interrupted_by: str | None = None
        self.recordings: list[TraceSink] = []

    async def connect(self) -> None:
        """Every member's connect phase in robot order (QTM once); on a failure the robots
        already reached are sent the stop and everything is closed."""
        try:
            for member in self.members:
                await member.connect()
        except BaseException:
            for member in self.members:
                await member.safe_stop()
            await self.shared.close()
            raise

    def attach(self, out_dir: Path, sinks: Callable[[Path], list[Any]], log: Callable[[Path], Any],
               recordings: Sequence[TraceSink] = ()) -> None:
        """Each member's sinks and replay log under ``out_dir/robots/<name>/``, and the fleet's
        own ``recordings`` (one run.rrd and one run.mcap with a tree per robot, as ``twin run``
        writes them): opened here with the fleet's ``RunInfo``, each member writing into them
        through its ``RobotChannel``, closed with the fleet summary."""
        self.out_dir = out_dir
        self.recordings = []
        info = fleet_run_info(self.scenario)
        for recording in recordings:
            recording.open(info)
            self.recordings.append(recording)
        for member in self.members:
            folder = out_dir / ROBOTS_DIR / member.name
            folder.mkdir(parents=True, exist_ok=True)
            channels = [RobotChannel(r, member.name) for r in self.recordings]
            member.attach([*sinks(folder), *channels], log(folder))

    async def run(self) -> dict[str, Any]:
        """Connect (unless done), run every member's loop as its own task, apply the stop
        policy (module docstring), close QTM, write ``fleet.csv`` and summarise."""
        wall_start = self.clock.now()
        await self.connect()
        tasks = {asyncio.get_running_loop().create_task(m.run()): m for m in self.members}
        try:
            pending = set(tasks)
            while pending:
                done, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
                for task in done:
                    self._after(tasks[task], pending, tasks)
        except asyncio.CancelledError:
            self._cancel(set(tasks), tasks, f"{self.interrupted_by or 'cancelled'}")
            await asyncio.gather(*tasks, return_exceptions=True)
            self._finish(wall_start)
            raise
        finally:
            await self.shared.close()
        self._finish(wall_start)
        return self.summary

    def _after(self, member: MemberRunner, pending: set[asyncio.Task],
               tasks: Mapping[asyncio.Task, MemberRunner]) -> None:
        """A member's run ended: an error other than its geofence stops every other robot."""
        summary = member.summary or {}
        if member.interrupted_by is not None:  # stopped by the fleet (or a signal): not a cause
            return
        if summary.get("status") == "error" and member.interlock is None:
            LOG.error("lab: robot %s failed (%s): stopping all robots", member.name,
                      summary.get("error"))
            self._cancel(pending, tasks, f"robot {member.name} failed: {summary.get('error')}")
        elif member.interlock is not None:
            LOG.error("lab: robot %s stopped by its interlock (%s); the others go on",
                      member.name, member.interlock)

    @staticmethod
    def _cancel(pending: set[asyncio.Task], tasks: Mapping[asyncio.Task, MemberRunner],
                why: str) -> None:
        for task in pending:
            member = tasks[task]
            member.interrupted_by = member.interrupted_by or why
            task.cancel()

    def _finish(self, wall_start_s: float) -> None:
        if self.summary is not None:
            return
        if self.out_dir is not None:
            with contextlib.suppress(OSError):
                self.shared.distances.write(self.out_dir / FLEET_CSV)
        errors = self._send_pairs()
        self.summary = json_safe(fleet_summary(
            self.scenario, {m.name: m.summary or {} for m in self.members},
            self.shared.distances.section(self.scenario.fleet.contact_distance_m),
            self.clock.now() - wall_start_s, self.shared.config))
        errors += close_all(self.recordings, self.summary)
        if errors:
            self.summary["sink_errors"] = [*self.summary.get("sink_errors", ()), *errors]

    def _send_pairs(self) -> list[str]:
        """The measured pair distances as the recordings' pair block (``PAIRS``), once."""
        if not self.recordings:
            return []
        block = self.shared.distances.block()
        errors = []
        for recording in self.recordings:
            try:
                recording.write(block)
            except Exception as exc:
                errors.append(f"{type(recording).__name__}: {type(exc).__name__}: {exc}")
        return errors


STATUS_ORDER = ("ok", "degraded", "error")
"""Member statuses from best to worst; the fleet's is its worst member's."""


def fleet_summary(scenario: Scenario, robots: Mapping[str, dict[str, Any]],
                  fleet: dict[str, Any], wall_s: float, config: RunnerConfig) -> dict[str, Any]:
    """The fleet's summary.json: the worst member on top (status, ``min_range_m``, ``safe``,
    ``breached_safety``), ``fleet`` (measured distances), ``robots`` (each member's lab
    summary) and a short ``lab`` section."""
    statuses = [s.get("status", "error") for s in robots.values()]
    worst = max(statuses, key=lambda s: STATUS_ORDER.index(s) if s in STATUS_ORDER else 2)
    errors = [f"{name}: {s['error']}" for name, s in robots.items() if s.get("error")]
    ranges = [s["min_range_m"] for s in robots.values() if s.get("min_range_m") is not None]
    safes = [s.get("safe") for s in robots.values()]
    expectations = [dict(e, robot=name) for name, s in robots.items()
                    for e in s.get("expectations", ())]
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "status": worst,
        "error": "; ".join(errors) or None,
        "timing": {"wall_s": wall_s, "mode": "lab"},
        "min_range_m": min(ranges) if ranges else None,
        "safe": None if None in safes else all(safes),
        "breached_safety": any(s.get("breached_safety") for s in robots.values()),
        "ticks": sum(s.get("ticks") or 0 for s in robots.values()),
        "expectations": expectations,
        "sink_errors": [f"{name}: {e}" for name, s in robots.items()
                        for e in s.get("sink_errors") or ()],
        "fleet": fleet,
        "robots": dict(robots),
        "lab": {"qtm": f"{config.qtm_host}:{config.qtm_port}", "stop_policy": STOP_POLICY,
                "robots": {name: (s.get("lab") or {}).get("robot") for name, s in robots.items()},
                "interlocks": {name: (s.get("lab") or {}).get("interlock")
                               for name, s in robots.items()}},
    }
