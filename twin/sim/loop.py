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

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from twin.controller.controller import CircumnavigationController
from twin.errors import RunInterrupted
from twin.law.binding import law_columns
from twin.law.bound import BoundLaw
from twin.scenario import Scenario
from twin.scenario.streams import RunGenerators, tick_times_ns
from twin.sim.ablation import ablate
from twin.sim.closed_loop import run_closed_loop
from twin.sim.compiled import glue as compiled_loop
from twin.sim.engine import EngineChoice, engine_choice
from twin.sim.interrupts import DeferredInterrupt
from twin.sim.outcome import run_outcome
from twin.sim.plant import Plant
from twin.sim.schedule import loop_schedule
from twin.trace.columns import Event, Trace, TraceSink
from twin.trace.run import RunResult, run_info
from twin.trace.sinks import close_all
from twin.trace.summary import summarize
from twin.trace.writer import TraceWriter
from twin.units import NS_PER_S


def run_scenario(
    scenario: Scenario, sinks: Sequence[TraceSink] = (), engine: str = "auto"
) -> RunResult:
    """Run one scenario headless and return its trace and summary.

    ``engine``: "python" runs ``run_closed_loop``; "compiled" the same loop in C
    (``compiled_loop``, the BLF range-only law only), giving the same numbers; "auto" the
    compiled loop where it was built and applies. ``summary["timing"]["engine"]`` says which ran.

    Never raises for a failing simulation: divergence or any other error ends the run with
    ``summary["status"] == "error"`` and the trace so far; every sink is closed either way.
    Ctrl-C closes the sinks too, then raises ``RunInterrupted`` carrying the result so far;
    it is held until the next tick boundary (``DeferredInterrupt``), so the trace and every
    sink end on whole rows and whole blocks.
    """
    choice = engine_choice(scenario, engine)
    with DeferredInterrupt() as interrupt:
        return _run(scenario, sinks, interrupt, choice)


def _run(
    scenario: Scenario, sinks: Sequence[TraceSink], interrupt: DeferredInterrupt,
    choice: EngineChoice,
) -> RunResult:
    wall_start = time.perf_counter()
    generators = RunGenerators.from_seed(scenario.seed)
    c = scenario.controller
    ticks = tick_times_ns(
        scenario.duration_ns, c.period_ns, round(c.jitter_s * NS_PER_S), generators.loop_jitter
    )
    trace = Trace(len(ticks), law_columns(scenario))
    plant, law = None, None
    writer = TraceWriter(scenario, trace, sinks)
    opened: list[TraceSink] = []
    with run_outcome() as outcome:
        info = run_info(scenario)
        for sink in sinks:
            sink.open(info)
            opened.append(sink)
        lat, per = round(scenario.mocap.latency_s * NS_PER_S), scenario.mocap.period_ns
        frame_for_tick = np.where(ticks >= lat, (ticks - lat) // per, -1)
        plant = Plant(scenario, generators, capture=np.unique(frame_for_tick[frame_for_tick >= 0]))
        controller = CircumnavigationController(scenario)  # one construction for both engines
        controller.estimator = ablate(scenario, controller.estimator, plant.physics)
        law = controller.law
        choice = choice.confirmed(compiled_loop.covered(controller, plant))
        if choice.engine == "compiled":
            schedule = loop_schedule(ticks, frame_for_tick, plant)
            compiled_loop.run_compiled(plant, controller, schedule, frame_for_tick, writer,
                                       interrupt)
        else:
            run_closed_loop(plant, controller, ticks, frame_for_tick, writer, interrupt)
        interrupt.raise_if_requested()
    status, error = outcome.status, outcome.error
    if error is not None:
        # after every row so far, so that it reaches the sinks with the last block
        t_ns = plant.now_ns if plant else 0
        if trace.n:
            t_ns = max(t_ns, writer.last_t_ns + 1)
        writer.add_event(Event(t_ns, "error", error, {}))
    writer.sinks = opened
    result = _finish(scenario, writer, plant, status, error, wall_start, choice, law)
    if outcome.interrupted or interrupt.requested:
        raise RunInterrupted(result)
    return result


def _finish(
    scenario: Scenario,
    writer: TraceWriter,
    plant: Plant | None,
    status: str,
    error: str | None,
    wall_start: float,
    choice: EngineChoice,
    law: BoundLaw | None,
) -> RunResult:
    """Last flush, summary (the law and engine as they ran), and every sink closed, whatever
    fails on the way."""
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
            **choice.to_timing(),
        }
        summary = summarize(
            scenario,
            writer.trace,
            status=status,
            error=error,
            timing=timing,
            mocap_lost=_frames_lost(plant, scenario),
            law=law,
        )
        if scenario.ablation.active:  # the law did not see the estimator's (r, rdot)
            summary["ablation"] = scenario.ablation.to_dict()
        if scenario.ideal_replaced:  # what the scenario file said, and what ran instead
            summary["ideal_replaced"] = {key: {"file": was, "ran": now}
                                         for key, was, now in scenario.ideal_replaced}
    finally:
        close_errors = close_all(writer.sinks, summary)
    if close_errors:
        summary["sink_errors"] = close_errors
    return RunResult(writer.trace, summary)


def _frames_lost(plant: Plant | None, scenario: Scenario) -> int:
    if plant is None:
        return 0
    count = scenario.duration_ns // plant.mocap.period_ns + 1
    return int(plant.mocap.lost_mask[:count].sum())


