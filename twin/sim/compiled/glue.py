"""The offline closed loop run by compiled code (``_loop.c``), configured from the live objects.

The same schedule as ``closed_loop.run_closed_loop`` (``loop_schedule``), the same MuJoCo calls
and the same controller arithmetic, float for float, at a fraction of the Python loop's cost per
tick. It covers the paper's configuration, the BLF law in range-only form on range from MoCap
with an Euler difference (``supports``); any other law, and an install without the extension
(no C compiler), run the Python loop.

Configuration, as MJX's ``put_model`` takes an ``MjModel``: ``configure`` takes the controller
the Python loop would run (``CircumnavigationController(scenario)``: its bound law, estimator,
watchdog and wheel conversion) and the plant (physics, MoCap), and reads every constant the C
code needs from them: the law's ``BLFParams`` (barrier floor included) and derived constants,
the watchdog's stop command (a copy of the controller ticked past ``stale_after_s``), the speed
unit and clamp, 2 pi and the clock's units from the modules those objects run. There is no
second path through the scenario. ``covered`` says whether the objects are the kinds the C code
mirrors.

The C interface: seven tuples laid out as ``_loop.LAYOUT`` (the named tuples of ``layout``,
checked at import), each array taken by the ``Loop`` through the buffer protocol with its
length.

Per block (``TraceWriter.block_ns`` of simulated time) the C code fills the trace columns of its
ticks; Python then derives range, bearing, ``eta_true`` and the events (``settle_filled``),
flushes the block to the sinks and checks for Ctrl-C. A physics warning or a law input the
Python code would reject ends the call; Python raises the same error the Python loop raises.
"""

from __future__ import annotations

import copy
import math
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from twin.control.blf import BLFParams, blf_range_only_scalar
from twin.controller.controller import CircumnavigationController
from twin.controller.estimator import RangeRateEstimator
from twin.law.builtin import BLFLaw
from twin.robot import drive, mocap
from twin.robot.drive import WheelCommand, unicycle_to_wheels
from twin.scenario import Scenario
from twin.sim.compiled import fingerprint
from twin.sim.compiled.layout import (
    GROUPS,
    TRACE_COLUMNS,
    ControllerConstants,
    DriveConstants,
    LawConstants,
    MocapBuffers,
    PhysicsHandles,
    Schedule,
    TraceColumns,
)
from twin.sim.interrupts import DeferredInterrupt
from twin.trace.writer import TraceWriter, column_step
from twin.units import NS_PER_S

if TYPE_CHECKING:
    from twin.sim.plant import Plant

try:
    from twin.sim.compiled._loop import FINGERPRINT, LAYOUT, Loop
except ImportError:  # built without a C compiler: the Python loop runs instead
    FINGERPRINT, LAYOUT, Loop = "", {}, None

PACKAGE_ROOT = Path(__file__).resolve().parents[2]

BLOCK_DONE, RUN_DONE, DIVERGED, LAW_INPUT = 0, 1, 2, 3

ENGINES = ("auto", "compiled", "python")
"""``run_scenario(engine=...)``: the compiled loop where it applies, or always one of the two."""


if Loop is not None and {name: group._fields for name, group in GROUPS.items()} != LAYOUT:
    raise ImportError(f"twin.sim.compiled._loop.LAYOUT {LAYOUT} does not match glue.GROUPS: "
                      "rebuild the extension with `pip install -e .`")


def available() -> bool:
    """Whether the extension was built."""
    return Loop is not None


@cache
def source_fingerprint() -> dict[str, str]:
    """The fingerprint of the mirrored sources as they are on disk now (once per process)."""
    return fingerprint.compute(PACKAGE_ROOT, built_fingerprint())


def built_fingerprint() -> dict[str, str]:
    """The fingerprint the extension was built with (empty without the extension)."""
    return fingerprint.decode(FINGERPRINT)


def drift() -> list[str]:
    """What changed since the extension was built: ``file:name`` of every Python definition in
    the mirrored closure and ``_loop.c`` whose hash differs (empty when the build is current)."""
    return fingerprint.changed(built_fingerprint(), source_fingerprint())


def supports(scenario: Scenario) -> bool:
    """Whether the compiled loop covers this scenario's controller: the BLF range-only law on
    range from MoCap, with the Euler difference over loop time or frame stamps, a still target,
    one robot (checked before the run; ``covered`` checks the objects built for it)."""
    c = scenario.controller
    return (
        c.law == "blf"
        and c.bearing_source == "range_only"
        and scenario.ranging.source == "mocap"
        and scenario.estimator.kind in ("euler_loop", "euler_stamp")
        and not scenario.ablation.active
        and not scenario.ideal
        and scenario.target.motion == "still"
        and scenario.fleet is None
    )


def covered(controller: CircumnavigationController, plant: Plant) -> str | None:
    """Why the C code does not mirror these objects, or None when it does: the built-in BLF law
    in range-only form, the Euler ``RangeRateEstimator``, no ranging radio."""
    law = controller.law.law
    if type(law) is not BLFLaw or law.use_bearing or type(law.params) is not BLFParams:
        return f"the controller's law is {type(law).__name__}, not BLFLaw in range-only form"
    if type(controller.estimator) is not RangeRateEstimator:
        return f"the estimator is {type(controller.estimator).__name__}, not RangeRateEstimator"
    if controller.radio_stale_ns is not None or plant.ranging is not None:
        return "range comes from a ranging radio"
    if plant.tracks_target:
        return "the MoCap tracks a moving target: the C loop knows only a fixed H"
    if plant.ideal:
        return "ideal = true: the exact wheel speeds of ideal actuation are not mirrored in C"
    return None


def law_constants(params: BLFParams) -> LawConstants:
    """The law's constants as ``_blf_core_scalar`` evaluates them (its products precomputed in
    its own order: ``g.k * V * q`` is ``(g.k * V) * q``)."""
    g, V = params.geometry, params.speed_mps
    delta2 = params.delta * params.delta
    return LawConstants(
        V, g.r_a, g.k, g.q_d, g.k * g.r_a, g.atan_beta, g.r_d, delta2,
        params.barrier_floor * delta2, params.kappa, g.k * V, int(params.direction != "cw"),
        np.arctan, np.log,
    )  # fmt: skip


def stop_command(controller: CircumnavigationController) -> WheelCommand:
    """The command the controller sends under its watchdog: a copy of it ticked, without a
    frame, just after ``stale_after_s`` (``drive.STOP`` as the controller holds it). A tick
    without a frame only rebinds the copy's own attributes, so a shallow copy leaves the
    controller as it was."""
    probe = copy.copy(controller)
    step = probe.tick(probe.stale_after_ns + 1, None)
    if not step.watchdog or step.turn_rate_radps != 0.0:
        raise RuntimeError("compiled loop: the controller's watchdog did not act as mirrored")
    return step.command


def drive_constants(controller: CircumnavigationController) -> DriveConstants:
    """The wheel conversion of ``unicycle_to_wheels`` (its module's unit and clamp) at the
    controller's speed, and its stop command."""
    stop = stop_command(controller)
    return DriveConstants(
        float(controller.speed_mps), drive.WHEEL_BASE_M, drive.SPEED_UNIT_MPS,
        drive.MAX_SPEED_UNITS, stop.left_units, stop.right_units, stop.left_mps, stop.right_mps,
        int(stop.saturated),
    )  # fmt: skip


def controller_constants(controller: CircumnavigationController) -> ControllerConstants:
    """The estimator's target and clock and the watchdog's timeout of a live controller."""
    estimator = controller.estimator
    return ControllerConstants(
        estimator.target_x, estimator.target_y, int(estimator.frame_clock),
        int(controller.stale_after_ns), float(NS_PER_S), math.hypot,
    )  # fmt: skip


def _contiguous(array: np.ndarray, dtype: type) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=dtype)


def _mocap_buffers(plant: Plant) -> MocapBuffers:
    sensor, n = plant.mocap, plant.mocap.frame_count
    floats = [np.zeros(n, dtype=np.float64) for _ in range(3)]
    return MocapBuffers(
        _contiguous(sensor.noise_table, np.float64), _contiguous(sensor.lost_mask, np.uint8),
        sensor.period_ns, sensor.latency_ns, mocap.TWO_PI, *floats,
        np.zeros(n, dtype=np.uint8), np.zeros(n, dtype=np.uint8),
    )  # fmt: skip


def _physics_handles(plant: Plant) -> PhysicsHandles:
    raw = plant.physics.raw_handles()
    return PhysicsHandles(
        raw.mj_step, raw.model, raw.data, raw.qfree, raw.qvel, raw.ctrl, raw.warning_counts,
        _contiguous(raw.warnings_seen, np.int32), raw.left_dof, raw.right_dof,
        raw.left_actuator, raw.right_actuator, raw.wheel_radius_m,
    )  # fmt: skip


def _trace_columns(writer: TraceWriter, units: tuple[np.ndarray, np.ndarray]) -> TraceColumns:
    cols = writer.trace.columns
    return TraceColumns(*(cols[name] for name in TRACE_COLUMNS.values()), *units)


def configure(
    controller: CircumnavigationController, plant: Plant, schedule: tuple[np.ndarray, ...],
    frame_for_tick: np.ndarray, writer: TraceWriter, units: tuple[np.ndarray, np.ndarray],
) -> tuple[NamedTuple, ...]:
    """The ``Loop``'s seven arguments, every constant read from the live objects."""
    why = covered(controller, plant)
    if why is not None:
        raise RuntimeError(f"the compiled loop does not mirror this controller: {why}")
    events = Schedule(*(_contiguous(a, np.int64) for a in schedule),
                      _contiguous(frame_for_tick, np.int64))
    return (events, _mocap_buffers(plant), _physics_handles(plant),
            controller_constants(controller), law_constants(controller.law.law.params),
            drive_constants(controller), _trace_columns(writer, units))


def run_compiled(
    plant: Plant,
    controller: CircumnavigationController,
    schedule: tuple[np.ndarray, ...],
    frame_for_tick: np.ndarray,
    writer: TraceWriter,
    interrupt: DeferredInterrupt,
) -> None:
    """``closed_loop.run_closed_loop`` in compiled code (see the module docstring), configured from
    ``controller`` and ``plant``; ``plant.now_ns`` and ``plant.steps`` are brought up to date
    when it ends, also when it raises."""
    if not available():
        raise RuntimeError("the compiled loop is not available (see compiled_loop.available)")
    ticks = writer.trace.capacity
    units = (np.zeros(ticks, dtype=np.int32), np.zeros(ticks, dtype=np.int32))
    loop = Loop(*configure(controller, plant, schedule, frame_for_tick, writer, units))
    step_at = column_step(writer.trace.columns, *units)
    start_steps, dt = plant.steps, plant.physics.model.opt.timestep
    try:
        while True:
            status = loop.run_block(writer.next_flush_ns)
            writer.settle_filled(loop.rows, step_at)
            writer.last_t_ns = loop.last_t_ns
            if status == BLOCK_DONE:
                writer.flush()
                interrupt.raise_if_requested()
            elif status == RUN_DONE:
                return
            elif status == DIVERGED:
                n = loop.fail_nstep
                plant.physics.diverged((start_steps + loop.done - n) * dt, n)
            else:
                _raise_law_input(controller, loop)
    finally:
        plant.steps = start_steps + loop.done
        plant.now_ns += loop.done * plant.step_ns


def _raise_law_input(controller: CircumnavigationController, loop: Any) -> None:
    """The error the Python controller raises for the tick the C code refused."""
    blf_range_only_scalar(loop.fail_r, loop.fail_rdot, controller.law.law.params)
    unicycle_to_wheels(controller.speed_mps, loop.fail_omega)
    raise RuntimeError(f"compiled loop refused r = {loop.fail_r}, rdot = {loop.fail_rdot}")
