"""Several robots circling one target on one simulation clock (``[[robots]]``, docs/fleet.md).

Python loop only. Each robot runs its own controller (the object the lab runs) on its own tick
times (its rate and jitter stream), with its own command link and radio; the ``FleetPlant``
steps one MuJoCo scene holding every robot, in blocks to the next event of any robot. At one
instant the robots tick in file order. Each robot's trace is a single-robot trace; the pair
block holds the true centre distance of every pair at every MoCap capture instant.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.controller.controller import CircumnavigationController
from twin.errors import RunInterrupted, ScenarioError
from twin.law.binding import law_columns
from twin.law.record import Neighbour
from twin.robot.mocap import MocapFrame
from twin.scenario import Scenario
from twin.scenario.streams import tick_times_ns
from twin.sim.engine import EngineChoice, engine_choice
from twin.sim.fleet_plant import FleetFrame, FleetPlant, member_generators, pair_distances
from twin.sim.interrupts import DeferredInterrupt
from twin.sim.outcome import run_outcome
from twin.trace.channel import RobotChannel
from twin.trace.columns import (
    PAIR_COLUMNS,
    PAIRS,
    Event,
    Trace,
    TraceBlock,
    TraceSink,
    pair_column,
)
from twin.trace.run import RunResult, fleet_run_info
from twin.trace.sinks import close_all
from twin.trace.summary import summarize
from twin.trace.writer import BLOCK_S, TraceWriter
from twin.units import NS_PER_S


@dataclass
class FleetResult:
    """A finished (or failed) fleet run: each robot's ``RunResult`` (its trace and its
    single-robot summary), the pair distances, and the fleet summary (``summary.json``)."""

    robots: dict[str, RunResult]
    pairs: dict[str, np.ndarray]
    summary: dict[str, Any]

    @property
    def trace(self) -> Trace:  # what RunInterrupted's handlers read of a single run
        return next(iter(self.robots.values())).trace


def run_fleet(scenario: Scenario, sinks: Sequence[TraceSink] = (),
              engine: str = "auto") -> FleetResult:
    """Run a fleet scenario headless: every robot's trace and summary, and the fleet summary.

    Never raises for a failing simulation (the run ends with ``status == "error"``, the traces
    so far, every sink closed); Ctrl-C is taken at the next tick boundary, closes the sinks and
    raises ``RunInterrupted`` carrying the result so far.
    """
    if scenario.fleet is None:
        raise ScenarioError("robots", None, "run_fleet needs several robots ([[robots]]); "
                            "one robot runs with run_scenario")
    choice = engine_choice(scenario, engine)  # "compiled" is refused here, before any work
    with DeferredInterrupt() as interrupt:
        return FleetRun(scenario, sinks, choice).run(interrupt)


class FleetRun:
    """One fleet run's state: the robots' controllers, ticks, traces and writers."""

    def __init__(self, scenario: Scenario, sinks: Sequence[TraceSink],
                 choice: EngineChoice) -> None:
        self.scenario, self.sinks, self.choice = scenario, list(sinks), choice
        self.members = scenario.fleet.members
        self.names = scenario.fleet.names
        self.ticks = [self._ticks(m.scenario, i) for i, m in enumerate(self.members)]
        self.traces = [Trace(len(t), law_columns(m.scenario))
                       for t, m in zip(self.ticks, self.members, strict=True)]
        self.writers = [TraceWriter(m.scenario, tr, [RobotChannel(s, m.name) for s in sinks])
                        for m, tr, in zip(self.members, self.traces, strict=True)]
        self.plant: FleetPlant | None = None
        self.controllers: list[CircumnavigationController] = []
        self.pair_rows: list[tuple[float, ...]] = []
        self._pairs_sent = 0
        self._last_range = [math.nan] * len(self.members)

    def _ticks(self, s: Scenario, i: int) -> np.ndarray:
        c = s.controller
        jitter = member_generators(self.members[i]).loop_jitter
        return tick_times_ns(s.duration_ns, c.period_ns, round(c.jitter_s * NS_PER_S), jitter)

    def run(self, interrupt: DeferredInterrupt) -> FleetResult:
        wall_start = time.perf_counter()
        opened: list[TraceSink] = []
        with run_outcome() as outcome:
            info = fleet_run_info(self.scenario)
            for sink in self.sinks:
                sink.open(info)
                opened.append(sink)
            self._loop(interrupt)
            interrupt.raise_if_requested()
        status, error = outcome.status, outcome.error
        if error is not None:
            t_ns = self.plant.now_ns if self.plant else 0
            for writer in self.writers:
                writer.add_event(Event(max(t_ns, writer.last_t_ns + 1), "error", error, {}))
        result = self._finish(opened, status, error, wall_start)
        if outcome.interrupted or interrupt.requested:
            raise RunInterrupted(result)
        return result

    def _loop(self, interrupt: DeferredInterrupt) -> None:
        last = max((int(t[-1]) + 1 for t in self.ticks if t.size), default=0)
        self.plant = plant = FleetPlant(self.scenario, radio_until_ns=last)
        for side in plant.robots:
            controller = CircumnavigationController(side.member.scenario)
            if side.ranging is not None:
                controller.estimator.attach(side.ranging)
            self.controllers.append(controller)
        share = self.scenario.fleet.neighbour_ranges
        lat, per = plant.mocap_latency_ns, plant.mocap_period_ns
        schedule = sorted((int(t), i, k) for i, ticks in enumerate(self.ticks)
                          for k, t in enumerate(ticks.tolist()))
        previous = [math.nan] * len(self.members)
        newest_used = [-1] * len(self.members)
        frames_seen = 0
        block_ns = next_pairs_ns = round(BLOCK_S * NS_PER_S)
        for t_ns, i, k in schedule:
            if interrupt.requested:
                raise KeyboardInterrupt
            plant.advance_to(t_ns)
            frames_seen = self._record_pairs(plant, frames_seen)
            n = (t_ns - lat) // per if t_ns >= lat else -1
            frame = plant.frames.get(n) if n >= 0 else None
            body = frame.bodies[i] if frame is not None else None
            controller = self.controllers[i]
            if share:
                controller.neighbours = self._neighbours(i, frame)
            tick = controller.tick(t_ns, body)
            self._last_range[i] = tick.range_meas_m
            command = tick.command
            plant.send_wheel_speeds(i, t_ns, command.left_mps, command.right_mps)
            side = plant.robots[i]
            now_s = t_ns / NS_PER_S
            self.writers[i].row(k, t_ns, now_s - previous[i], side.body.pose(),
                                side.body.wheel_speeds(), tick)
            previous[i] = now_s
            newest_used[i] = n
            plant.discard_frames_before(min(newest_used))
            if t_ns >= next_pairs_ns:  # the pair block goes out as often as the robots' blocks
                self._send_pairs(final=False)
                next_pairs_ns = t_ns + block_ns

    def _neighbours(self, i: int, frame: FleetFrame | None) -> tuple[Neighbour, ...]:
        """Robot i's view of the others in frame (``Neighbour``): measured centre distance,
        their own last measured range, the frame's capture time."""
        out = []
        mine: MocapFrame | None = frame.bodies[i] if frame is not None else None
        for j, name in enumerate(self.names):
            if j == i:
                continue
            distance = stamp = math.nan
            if mine is not None and mine.valid and frame.bodies[j].valid:
                other = frame.bodies[j]
                distance = math.hypot(mine.x_m - other.x_m, mine.y_m - other.y_m)
                stamp = frame.capture_ns / NS_PER_S
            out.append(Neighbour(name, distance, self._last_range[j], stamp))
        return tuple(out)

    def _record_pairs(self, plant: FleetPlant, seen: int) -> int:
        """Append the true pair distances of every frame captured since ``seen``."""
        for n in sorted(k for k in plant.frames if k >= seen):
            frame = plant.frames[n]
            d = pair_distances(frame.true_poses)
            self.pair_rows.append((frame.capture_ns, frame.capture_ns / NS_PER_S,
                                   float(d.min()), *d.tolist()))
            seen = n + 1
        return seen

    def pair_names(self) -> list[str]:
        names = self.names
        return [pair_column(names[i], names[j]) for i in range(len(names))
                for j in range(i + 1, len(names))]

    def pair_columns(self, start: int = 0, stop: int | None = None) -> dict[str, np.ndarray]:
        keys = [*PAIR_COLUMNS, *self.pair_names()]
        rows = self.pair_rows[start:stop]
        table = np.array(rows, dtype=np.float64).reshape(len(rows), len(keys))
        columns = {key: table[:, c] for c, key in enumerate(keys)}
        columns["t_ns"] = table[:, 0].astype(np.int64)
        return columns

    def _send_pairs(self, final: bool) -> None:
        start, stop = self._pairs_sent, len(self.pair_rows)
        if stop <= start and not final:
            return
        block = TraceBlock(start, stop, self.pair_columns(start, stop), (), robot=PAIRS)
        for sink in self.sinks:
            sink.write(block)
        self._pairs_sent = stop

    def _finish(self, opened: list[TraceSink], status: str, error: str | None,
                wall_start: float) -> FleetResult:
        """Last flush, every robot's summary and the fleet's, every sink closed whatever fails."""
        summary: dict[str, Any] | None = None
        self.sinks = opened
        for writer, name in zip(self.writers, self.names, strict=True):
            writer.sinks = [RobotChannel(s, name) for s in opened]
        robots: dict[str, RunResult] = {}
        try:
            try:
                for writer in self.writers:
                    writer.flush(final=True)
                self._send_pairs(final=True)
            except Exception as exc:
                status = "error"
                error = (f"{error}; " if error else "") + \
                    f"recording failed: {type(exc).__name__}: {exc}"
            timing = {"wall_s": time.perf_counter() - wall_start,
                      "physics_steps": self.plant.steps if self.plant else 0,
                      **self.choice.to_timing()}
            for i, member in enumerate(self.members):
                law = self.controllers[i].law if i < len(self.controllers) else None
                robots[member.name] = RunResult(self.traces[i], summarize(
                    member.scenario, self.traces[i], status=status, error=error, timing=timing,
                    mocap_lost=self._frames_lost(i), law=law))
            summary = fleet_summary(self.scenario, robots, self.pair_columns(), status, error,
                                    timing, self.plant)
        finally:
            close_errors = close_all(opened, summary)
        if close_errors:
            summary["sink_errors"] = close_errors
        return FleetResult(robots, self.pair_columns(), summary)

    def _frames_lost(self, i: int) -> int:
        if self.plant is None:
            return 0
        mocap = self.plant.robots[i].mocap
        count = self.scenario.duration_ns // mocap.period_ns + 1
        return int(mocap.lost_mask[:count].sum())


def fleet_summary(scenario: Scenario, robots: dict[str, RunResult], pairs: dict[str, np.ndarray],
                  status: str, error: str | None, timing: dict[str, Any],
                  plant: FleetPlant | None) -> dict[str, Any]:
    """The fleet's ``summary.json``: the worst robot on top (closest approach to H, any breach,
    all safe), the robot-to-robot figures under ``fleet``, every robot's own under ``robots``."""
    fleet = scenario.fleet
    each = {name: result.summary for name, result in robots.items()}
    ranges = [s["min_range_m"] for s in each.values() if s.get("min_range_m") is not None]
    figures = robot_distance_figures(fleet.names, pairs, fleet.contact_distance_m)
    contact_pairs = sorted({(i, j) for _, i, j in plant.contacts}) if plant else []
    figures["mujoco_contact_pairs"] = [[fleet.names[i], fleet.names[j]] for i, j in contact_pairs]
    mujoco_at = plant.contacts[0][0] / NS_PER_S if plant and plant.contacts else None
    figures["mujoco_contact_time_s"] = mujoco_at
    if mujoco_at is not None:  # the geometry touched (tyres stick out beyond the shell)
        centre_at = figures["contact_time_s"]
        figures["touched"] = True
        figures["contact_time_s"] = mujoco_at if centre_at is None else min(centre_at, mujoco_at)
    first = next(iter(each.values()))
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "duration_s": max(s["duration_s"] for s in each.values()),
        "planned_duration_s": scenario.duration_s,
        "robot_count": len(fleet.members),
        "min_range_m": min(ranges) if ranges else None,
        "safety_breaches": sum(s.get("safety_breaches", 0) for s in each.values()),
        "safe": status == "ok" and all(s["safe"] for s in each.values()),
        "touched": figures["touched"],
        "status": status,
        "error": error,
        "target": first["target"],
        "timing": timing,
        "fleet": figures,
        "robots": each,
        "expectations": [{**e, "rule": f"{name}: {e.get('rule')}"}
                         for name, s in each.items() for e in s.get("expectations", ())],
    }


def robot_distance_figures(names: Sequence[str], pairs: dict[str, np.ndarray],
                           contact_distance_m: float) -> dict[str, Any]:
    """Closest centre distance of any two robots over the pair rows, which pair and when,
    whether (and first when) any two came within ``contact_distance_m``, and for how long in all
    (``time_within_contact_distance_s``: the capture instants with some pair within it, times
    the MoCap period) (``fleet_summary`` adds MuJoCo's own contacts: side by side, the tyres
    touch at 0.147 m)."""
    t, d = pairs["t_s"], pairs["min_distance_m"]
    out: dict[str, Any] = {"robots": list(names), "contact_distance_m": contact_distance_m,
                           "min_robot_distance_m": None, "closest_pair": None,
                           "closest_time_s": None, "touched": False, "contact_time_s": None,
                           "time_within_contact_distance_s": 0.0}
    if not t.size:
        return out
    k = int(np.argmin(d))
    columns = [pair_column(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    pair_names = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    closest = min(range(len(columns)), key=lambda c: pairs[columns[c]][k])
    touching = np.flatnonzero(d < contact_distance_m)
    period = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    out.update(min_robot_distance_m=float(d[k]), closest_pair=list(pair_names[closest]),
               closest_time_s=float(t[k]), touched=bool(touching.size),
               contact_time_s=float(t[touching[0]]) if touching.size else None,
               time_within_contact_distance_s=touching.size * period)
    return out


