"""The closed loop on one simulation clock in integer nanoseconds.

Every part runs at its own rate:

- physics: MuJoCo steps of ``physics.timestep_s``, advanced in blocks (``mj_step(..., nstep=N)``)
  between loop events, with no per-step Python;
- MoCap: frame n captured at n / rate_hz, arriving ``mocap.latency_s`` later (``mocap``);
- controller: tick k at k / rate_hz + U(-jitter_s, +jitter_s), using the newest arrived frame
  (``controller``);
- link: each wheel command takes effect ``link.latency_s`` after its tick, on the next physics
  step boundary (``drive.CommandLink``).

``Plant`` is the robot side (physics + link + MoCap) and is reused by ``twin serve``;
``run_scenario`` puts the controller in the loop and fills the trace.
"""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.controller.controller import CircumnavigationController
from twin.errors import ScenarioError, SimulationDivergedError
from twin.robot.drive import CommandLink, WheelCommand, due_ns
from twin.robot.hardware import BODY_RADIUS_M, MAX_WHEEL_SPEED_MPS
from twin.robot.mocap import MocapFrame, MocapSensor
from twin.robot.physics import KheperaPhysics
from twin.scenario import Scenario, scenario_to_dict
from twin.sim.compiled import glue as compiled_loop
from twin.sim.interrupts import DeferredInterrupt
from twin.trace.columns import Event, RunInfo, Trace, TraceSink
from twin.trace.summary import summarize
from twin.trace.writer import TraceWriter
from twin.units import NS_PER_S


@dataclass(frozen=True)
class RunGenerators:
    """Independent random streams of one run, derived from the scenario seed in a fixed order."""

    mocap_noise: np.random.Generator
    mocap_dropout: np.random.Generator
    loop_jitter: np.random.Generator

    @classmethod
    def from_seed(cls, seed: int) -> RunGenerators:
        noise, dropout, jitter = np.random.SeedSequence(seed).spawn(3)
        return cls(
            np.random.default_rng(noise),
            np.random.default_rng(dropout),
            np.random.default_rng(jitter),
        )


def tick_times_ns(
    duration_ns: int, period_ns: int, jitter_ns: int, rng: np.random.Generator
) -> np.ndarray:
    """Controller tick times: k * period + U(-jitter, +jitter), first tick at 0, all < duration."""
    count = -(-duration_ns // period_ns)
    nominal = np.arange(count, dtype=np.int64) * period_ns
    offsets = np.rint(rng.uniform(-jitter_ns, jitter_ns, count)).astype(np.int64)
    offsets[0] = 0
    ticks = nominal + offsets
    return ticks[ticks < duration_ns]


class Plant:
    """The robot side of the loop: MuJoCo physics, the command link and the simulated MoCap.

    Args:
        scenario: the validated scenario.
        generators: random streams (only the MoCap ones are used here).
        capture: frame numbers to capture, ascending; ``None`` captures every frame.
        physics: an existing accessor to reuse (reset here), else a new one.
    """

    def __init__(
        self,
        scenario: Scenario,
        generators: RunGenerators,
        capture: np.ndarray | None = None,
        physics: KheperaPhysics | None = None,
    ) -> None:
        self.scenario = scenario
        self.physics = physics or KheperaPhysics(scenario.physics.timestep_s)
        self.step_ns = scenario.physics.timestep_ns
        c, r = scenario.circles, scenario.robot
        self.physics.place_markers(
            (scenario.target.x_m, scenario.target.y_m), c.desired_m, c.auxiliary_m, c.safety_m
        )
        self.physics.reset(r.x_m, r.y_m, r.heading_rad, 0.0 if r.start_from_rest else r.speed_mps)
        self.mocap = MocapSensor(
            scenario.mocap, scenario.duration_ns, generators.mocap_noise, generators.mocap_dropout
        )
        self.link = CommandLink(round(scenario.link.latency_s * NS_PER_S), self.step_ns)
        if capture is None:
            capture = np.arange(self.mocap.frame_count, dtype=np.int64)
        self._capture_ns = (np.asarray(capture, dtype=np.int64) * self.mocap.period_ns).tolist()
        self._capture_frames = np.asarray(capture, dtype=np.int64).tolist()
        self._next_capture = 0
        self.frames: dict[int, MocapFrame] = {}
        self.now_ns = 0
        self.steps = 0
        if not r.start_from_rest:
            self.physics.set_wheel_speeds(r.speed_mps, r.speed_mps)

    def send_wheel_speeds(self, t_ns: int, left_mps: float, right_mps: float) -> int:
        """A wheel command sent at ``t_ns``; returns when it takes effect [ns]."""
        return self.link.send(t_ns, left_mps, right_mps)

    def _step_to(self, t_ns: int) -> None:
        n = (t_ns - self.now_ns) // self.step_ns
        if n > 0:
            try:
                self.physics.step(n)
            except SimulationDivergedError:
                self.now_ns += n * self.step_ns
                raise
            self.now_ns += n * self.step_ns
            self.steps += n

    def advance_to(self, t_ns: int) -> None:
        """Step physics to the last step boundary <= ``t_ns``, capturing frames and applying
        commands at their own instants on the way."""
        capture_ns, link = self._capture_ns, self.link
        while True:
            cap = capture_ns[self._next_capture] if self._next_capture < len(capture_ns) else None
            due = link.next_due_ns()
            event = min(x for x in (cap, due, t_ns + 1) if x is not None)
            if event > t_ns:
                break
            self._step_to(event)
            if due == event:
                _, left, right = link.pop()
                self.physics.set_wheel_speeds(left, right)
            if cap == event:
                n = self._capture_frames[self._next_capture]
                self._next_capture += 1
                self.frames[n] = self.mocap.measure(n, *self.physics.pose())
        self._step_to(t_ns)

    def take_frame(self, n: int) -> MocapFrame | None:
        """The captured frame n (removed from the buffer), or None for n < 0."""
        return self.frames.pop(n, None) if n >= 0 else None


@dataclass
class RunResult:
    """A finished (or failed) run: the trace and the summary dict (``summary.json``)."""

    trace: Trace
    summary: dict[str, Any]


def run_geometry(scenario: Scenario) -> dict[str, Any]:
    c = scenario.circles
    return {
        "target_xy": [scenario.target.x_m, scenario.target.y_m],
        "desired_m": c.desired_m,
        "auxiliary_m": c.auxiliary_m,
        "safety_m": c.safety_m,
        "body_radius_m": BODY_RADIUS_M,
        "wheel_limit_mps": MAX_WHEEL_SPEED_MPS,
    }


def run_info(scenario: Scenario) -> RunInfo:
    return RunInfo(
        name=scenario.name,
        seed=scenario.seed,
        duration_s=scenario.duration_s,
        scenario=scenario_to_dict(scenario),
        geometry=run_geometry(scenario),
        recording_id=f"{scenario.name}-seed{scenario.seed}-{uuid.uuid4().hex[:8]}",
    )


def run_scenario(
    scenario: Scenario, sinks: Sequence[TraceSink] = (), engine: str = "auto"
) -> RunResult:
    """Run one scenario headless and return its trace and summary.

    ``engine``: "python" runs ``_closed_loop``; "compiled" the same loop in C
    (``compiled_loop``, the BLF range-only law only), giving the same numbers; "auto" the
    compiled loop where it was built and applies. ``summary["timing"]["engine"]`` says which ran.

    Never raises for a failing simulation: divergence or any other error ends the run with
    ``summary["status"] == "error"`` and the trace so far; every sink is closed either way.
    Ctrl-C closes the sinks too, then raises ``RunInterrupted`` carrying the result so far;
    it is held until the next tick boundary (``DeferredInterrupt``), so the trace and every
    sink end on whole rows and whole blocks.
    """
    engine = choose_engine(scenario, engine)
    with DeferredInterrupt() as interrupt:
        return _run(scenario, sinks, interrupt, engine)


def choose_engine(scenario: Scenario, engine: str) -> str:
    """"python" or "compiled" for ``run_scenario(engine=...)``; a clear error before any work."""
    if engine not in compiled_loop.ENGINES:
        raise ScenarioError("engine", engine, f"must be one of {', '.join(compiled_loop.ENGINES)}")
    fits = compiled_loop.available() and compiled_loop.supports(scenario)
    if engine == "compiled" and not fits:
        why = ("the extension twin.sim.compiled._loop was not built, or MuJoCo's "
               "mj_step cannot be found for it"
               if not compiled_loop.available()
               else 'it runs only controller.law = "blf" with bearing_source = "range_only"')
        raise ScenarioError("engine", engine, why)
    return "compiled" if engine == "compiled" or (engine == "auto" and fits) else "python"


def _run(
    scenario: Scenario, sinks: Sequence[TraceSink], interrupt: DeferredInterrupt, engine: str
) -> RunResult:
    wall_start = time.perf_counter()
    generators = RunGenerators.from_seed(scenario.seed)
    c = scenario.controller
    ticks = tick_times_ns(
        scenario.duration_ns, c.period_ns, round(c.jitter_s * NS_PER_S), generators.loop_jitter
    )
    trace = Trace(len(ticks))
    status, error, interrupted = "ok", None, False
    plant = None
    writer = TraceWriter(scenario, trace, sinks)
    opened: list[TraceSink] = []
    try:
        info = run_info(scenario)
        for sink in sinks:
            sink.open(info)
            opened.append(sink)
        lat, per = round(scenario.mocap.latency_s * NS_PER_S), scenario.mocap.period_ns
        frame_for_tick = np.where(ticks >= lat, (ticks - lat) // per, -1)
        plant = Plant(scenario, generators, capture=np.unique(frame_for_tick[frame_for_tick >= 0]))
        if engine == "compiled":
            schedule = loop_schedule(ticks, frame_for_tick, plant)
            compiled_loop.run_compiled(plant, scenario, schedule, frame_for_tick, writer, interrupt)
        else:
            controller = CircumnavigationController(scenario)
            _closed_loop(plant, controller, ticks, frame_for_tick, writer, interrupt)
        interrupt.raise_if_requested()
    except SimulationDivergedError as exc:
        status, error = "error", str(exc)
    except KeyboardInterrupt:
        status, error, interrupted = "error", "interrupted (Ctrl-C)", True
    except Exception as exc:  # a run must always end with readable logs and a summary
        status, error = "error", f"{type(exc).__name__}: {exc}"
    if error is not None:
        # after every row so far, so that it reaches the sinks with the last block
        t_ns = plant.now_ns if plant else 0
        if trace.n:
            t_ns = max(t_ns, writer.last_t_ns + 1)
        writer.add_event(Event(t_ns, "error", error, {}))
    writer.sinks = opened
    result = _finish(scenario, writer, plant, status, error, wall_start, engine)
    if interrupted or interrupt.requested:
        raise RunInterrupted(result)
    return result


def _finish(
    scenario: Scenario,
    writer: TraceWriter,
    plant: Plant | None,
    status: str,
    error: str | None,
    wall_start: float,
    engine: str,
) -> RunResult:
    """Last flush, summary, and every sink closed, whatever fails on the way."""
    summary: dict[str, Any] | None = None
    try:
        try:
            writer.flush(final=True)
        except Exception as exc:
            status = "error"
            error = f"{error}; " if error else ""
            error += f"recording failed: {type(exc).__name__}: {exc}"
        timing = {
            "wall_s": time.perf_counter() - wall_start,
            "physics_steps": plant.steps if plant else 0,
            "engine": engine,
        }
        summary = summarize(
            scenario,
            writer.trace,
            status=status,
            error=error,
            timing=timing,
            mocap_lost=_frames_lost(plant, scenario),
        )
    finally:
        close_errors = _close_all(writer.sinks, summary)
    if close_errors:
        summary["sink_errors"] = close_errors
    return RunResult(writer.trace, summary)


def _close_all(sinks: Sequence[TraceSink], summary: dict[str, Any] | None) -> list[str]:
    """Close every sink even if one of them raises; return what went wrong."""
    errors = []
    for sink in sinks:
        try:
            sink.close(summary)
        except Exception as exc:
            errors.append(f"{type(sink).__name__}: {type(exc).__name__}: {exc}")
    return errors


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run: the sinks are closed and ``result`` holds the run so far."""

    def __init__(self, result: RunResult) -> None:
        super().__init__("run interrupted")
        self.result = result


def _frames_lost(plant: Plant | None, scenario: Scenario) -> int:
    if plant is None:
        return 0
    count = scenario.duration_ns // plant.mocap.period_ns + 1
    return int(plant.mocap.lost_mask[:count].sum())


CAPTURE, COMMAND, TICK = 0, 1, 2


def loop_schedule(
    ticks: np.ndarray, frame_for_tick: np.ndarray, plant: Plant
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every event of the run in processing order: int64 arrays of times [ns], kinds, indices
    and the physics steps to take before each.

    All instants are known before the run starts: captures of the frames the ticks will read,
    each tick, and each tick's command taking effect ``link.latency_s`` later on the step grid.
    At one instant: captures first, then commands of earlier ticks, then the tick, then a command
    the tick itself sends with zero delay (the order ``Plant.advance_to`` would follow).
    """
    step, latency = plant.step_ns, plant.link.latency_ns
    frames = np.asarray(plant._capture_frames, dtype=np.int64)
    due = due_ns(ticks, latency, step)
    due = np.maximum.accumulate(due) if due.size else due  # FIFO, as CommandLink.send keeps it
    k = np.arange(ticks.size, dtype=np.int64)
    times = np.concatenate((frames * plant.mocap.period_ns, due, ticks))
    kinds = np.concatenate(
        (np.full(frames.size, CAPTURE), np.full(k.size, COMMAND), np.full(k.size, TICK))
    )
    index = np.concatenate((frames, k, k))
    sequence = np.concatenate((np.full(frames.size, -1), k, k))
    order = np.lexsort((kinds == COMMAND, sequence, times))
    times = times[order]
    nsteps = np.diff(times // step, prepend=plant.now_ns // step)
    return times, kinds[order], index[order], nsteps


def _closed_loop(
    plant: Plant,
    controller: CircumnavigationController,
    ticks: np.ndarray,
    frame_for_tick: np.ndarray,
    writer: TraceWriter,
    interrupt: DeferredInterrupt,
) -> None:
    """Run the schedule: physics in blocks between events, no per-physics-step Python.

    The physics steps before each event are known in advance (every instant is), so the loop
    only steps, captures, applies and ticks; ``plant.now_ns`` and ``plant.steps`` are brought up
    to date when it ends, also when the physics raises.
    """
    physics, mocap, step_ns = plant.physics, plant.mocap, plant.step_ns
    schedule = loop_schedule(ticks, frame_for_tick, plant)
    times, kinds, indices, nsteps = (a.tolist() for a in schedule)
    frame_numbers = frame_for_tick.tolist()
    frames: dict[int, MocapFrame] = {}
    commands: list[WheelCommand | None] = [None] * len(frame_numbers)
    pose, wheel_speeds = physics.pose, physics.wheel_speeds
    mj_step, model, data, warnings, seen = physics.step_handles()
    dt = model.opt.timestep
    start_steps, done = plant.steps, 0
    previous_s = math.nan
    try:
        for n, t_ns, kind, i in zip(nsteps, times, kinds, indices, strict=True):
            if n:
                mj_step(model, data, n)  # KheperaPhysics.step, written out (hot path)
                done += n
                if warnings.tobytes() != seen:
                    physics.diverged((start_steps + done - n) * dt, n)
            if kind == TICK:
                if interrupt.requested:  # the safe point: every row so far is whole
                    raise KeyboardInterrupt
                f = frame_numbers[i]
                step = controller.tick(t_ns, frames.pop(f, None) if f >= 0 else None)
                commands[i] = step.command
                now_s = t_ns / NS_PER_S
                writer.row(i, t_ns, now_s - previous_s, pose(), wheel_speeds(), step)
                previous_s = now_s
            elif kind == COMMAND:
                command = commands[i]
                physics.set_wheel_speeds(command.left_mps, command.right_mps)
            else:
                frames[i] = mocap.measure(i, *pose())
    finally:
        plant.steps = start_steps + done
        plant.now_ns += done * step_ns
