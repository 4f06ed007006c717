"""The closed loop in Python: the reference the compiled loop must match, tick by tick.

It also runs what the compiled loop does not cover, among them range from a ranging radio: the
radio's readings are taken at their own instants from the true range (``range_events``) and
reach the controller's estimator through the plant's ``RangeFeed``."""

from __future__ import annotations

import math

import numpy as np

from twin.controller.controller import CircumnavigationController
from twin.robot.drive import WheelCommand
from twin.robot.mocap import MocapFrame
from twin.sim.interrupts import DeferredInterrupt
from twin.sim.plant import Plant
from twin.sim.range_events import RANGE, with_range_captures
from twin.sim.schedule import COMMAND, TICK, loop_schedule
from twin.trace.writer import TraceWriter
from twin.units import NS_PER_S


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
    feed, hx, hy = plant.ranging, plant.scenario.target.x_m, plant.scenario.target.y_m
    if feed is not None:
        last = int(ticks[-1]) + 1 if ticks.size else 0
        captures = feed.sensor.capture_times_ns(last)
        schedule = with_range_captures(schedule, captures, step_ns, plant.now_ns)
        controller.estimator.attach(feed)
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
            elif kind == RANGE:
                x, y, _ = pose()
                feed.capture(i, math.hypot(x - hx, y - hy))
            else:
                frames[i] = mocap.measure(i, *pose())
    finally:
        plant.steps = start_steps + done
        plant.now_ns += done * step_ns
