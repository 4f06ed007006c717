"""The closed loop in Python: the reference the compiled loop must match, tick by tick.

It also runs what the compiled loop does not cover, among them range from a ranging radio: the
radio's readings are taken at their own instants from the true range (``range_events``) and
reach the controller's estimator through the plant's ``RangeFeed``. A moving target is the
physics' target body: a radio reading is |p - H| at its instant, a MoCap frame measures both
bodies (``Plant.measure``)."""

from __future__ import annotations

import math

import numpy as np

from twin.controller.controller import CircumnavigationController, ControlStep
from twin.robot.drive import WheelCommand, exact_wheels
from twin.robot.mocap import MocapFrame
from twin.sim.interrupts import DeferredInterrupt
from twin.sim.plant import Plant
from twin.sim.range_events import RANGE, with_range_captures
from twin.sim.schedule import COMMAND, TICK, loop_schedule
from twin.trace.writer import TraceWriter
from twin.units import NS_PER_S


def run_closed_loop(
    plant: Plant,
    controller: CircumnavigationController,
    ticks: np.ndarray,
    frame_for_tick: np.ndarray,
    writer: TraceWriter,
    interrupt: DeferredInterrupt,
) -> None:
    """Run the schedule of one run: physics in blocks between events, no per-physics-step Python.

    ticks: the controller's tick times [ns]; frame_for_tick: the MoCap frame each tick reads (-1:
    none has arrived yet); writer: fills the trace row of each tick; interrupt: Ctrl-C is taken
    at the next tick boundary (``KeyboardInterrupt``).

    The physics steps before each event are known in advance (every instant is,
    ``loop_schedule``), so the loop only steps (``KheperaPhysics.step``), captures, applies and
    ticks; ``plant.now_ns`` and ``plant.steps`` are brought up to date when it ends, also when
    the physics raises ``SimulationDivergedError``.
    """
    physics, mocap, step_ns = plant.physics, plant.mocap, plant.step_ns
    schedule = loop_schedule(ticks, frame_for_tick, plant)
    feed, target = plant.ranging, physics.target_position
    if feed is not None:
        last = int(ticks[-1]) + 1 if ticks.size else 0
        captures = feed.sensor.capture_times_ns(last)
        schedule = with_range_captures(schedule, captures, step_ns, plant.now_ns)
        controller.estimator.attach(feed)
    times, kinds, indices, nsteps = (a.tolist() for a in schedule)
    frame_numbers = frame_for_tick.tolist()
    frames: dict[int, MocapFrame] = {}
    commands: list[WheelCommand | None] = [None] * len(frame_numbers)
    step, pose, wheel_speeds = physics.step, physics.pose, physics.wheel_speeds
    start_steps, done = plant.steps, 0
    previous_s = math.nan
    speed = plant.scenario.robot.speed_mps if plant.ideal else None
    tracks_target = plant.tracks_target
    try:
        for n, t_ns, kind, i in zip(nsteps, times, kinds, indices, strict=True):
            if n:
                done += n
                step(n)
            if kind == TICK:
                if interrupt.requested:  # the safe point: every row so far is whole
                    raise KeyboardInterrupt
                f = frame_numbers[i]
                tick = controller.tick(t_ns, frames.pop(f, None) if f >= 0 else None)
                if speed is not None:
                    tick = ideal_step(tick, speed)
                commands[i] = tick.command
                now_s = t_ns / NS_PER_S
                writer.row(i, t_ns, now_s - previous_s, pose(), wheel_speeds(), tick)
                previous_s = now_s
            elif kind == COMMAND:
                command = commands[i]
                physics.set_wheel_speeds(command.left_mps, command.right_mps)
            elif kind == RANGE:
                x, y, _ = pose()
                hx, hy = target()
                feed.capture(i, math.hypot(x - hx, y - hy))
            elif tracks_target:
                frames[i] = mocap.measure_with_target(i, *pose(), *target())
            else:
                frames[i] = mocap.measure(i, *pose())
    finally:
        plant.steps = start_steps + done
        plant.now_ns += done * step_ns


def ideal_step(tick: ControlStep, speed_mps: float) -> ControlStep:
    """The tick with ideal actuation (``ideal = true``): its command replaced by the exact wheel
    speeds V -+ Omega d_w / 2 of its turn rate (``drive.exact_wheels``: no speed units, no
    clamp); a watchdog stop stays a stop."""
    if tick.watchdog:
        return tick
    command = exact_wheels(speed_mps, tick.turn_rate_radps)
    return ControlStep(tick.range_meas_m, tick.range_rate_est_mps, tick.period_s,
                       tick.turn_rate_radps, tick.eta, tick.inside_aux, tick.barrier_breach,
                       tick.frame_lost, tick.watchdog, command, tick.diagnostics)
