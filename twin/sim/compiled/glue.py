"""The offline closed loop run by compiled code (``_compiled_loop.c``), block by block.

The same schedule as ``loop._closed_loop`` (``loop_schedule``), the same MuJoCo calls and the
same controller arithmetic, float for float, at about a tenth of the Python loop's cost per tick.
It covers the paper's configuration, the BLF law in range-only form (``supports``); any other
law, and an install without the extension (no C compiler), run the Python loop.

Per block (``TraceWriter.block_ns`` of simulated time) the C code fills the trace columns of its
ticks; Python then derives range, bearing, ``eta_true`` and the events (``settle_filled``),
flushes the block to the sinks and checks for Ctrl-C. A physics warning or a law input the
Python code would reject ends the call; Python raises the same error the Python loop raises.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from twin.control.blf import blf_range_only_scalar
from twin.robot.drive import unicycle_to_wheels
from twin.robot.hardware import MAX_SPEED_UNITS, SPEED_UNIT_MPS, WHEEL_BASE_M
from twin.robot.physics import mj_step_address
from twin.scenario import Scenario
from twin.scenario.design import blf_params_for
from twin.sim.compiled import fingerprint
from twin.sim.interrupts import DeferredInterrupt
from twin.trace.writer import TraceWriter, column_step
from twin.units import NS_PER_S

if TYPE_CHECKING:
    from twin.sim.plant import Plant

try:
    from twin.sim.compiled._loop import FINGERPRINT, Loop
except ImportError:  # built without a C compiler: the Python loop runs instead
    FINGERPRINT, Loop = "", None

PACKAGE_ROOT = Path(__file__).resolve().parents[2]

BLOCK_DONE, RUN_DONE, DIVERGED, LAW_INPUT = 0, 1, 2, 3

ENGINES = ("auto", "compiled", "python")
"""``run_scenario(engine=...)``: the compiled loop where it applies, or always one of the two."""


def available() -> bool:
    """Whether the extension was built and MuJoCo's ``mj_step`` can be found for it."""
    return Loop is not None and mj_step_address() is not None


@cache
def source_fingerprint() -> dict[str, str]:
    """The fingerprint of the mirrored sources as they are on disk now (once per process)."""
    return fingerprint.compute(PACKAGE_ROOT, built_fingerprint())


def built_fingerprint() -> dict[str, str]:
    """The fingerprint the extension was built with (empty without the extension)."""
    return fingerprint.decode(FINGERPRINT)


def drift() -> list[str]:
    """What changed since the extension was built: ``file:name`` of every mirrored Python
    definition and ``_loop.c`` whose hash differs (empty when the build is current)."""
    return fingerprint.changed(built_fingerprint(), source_fingerprint())


def supports(scenario: Scenario) -> bool:
    """Whether the compiled loop covers this scenario's controller: the BLF range-only law on
    range from MoCap, with the Euler difference over loop time or frame stamps."""
    c = scenario.controller
    return (
        c.law == "blf"
        and c.bearing_source == "range_only"
        and scenario.ranging.source == "mocap"
        and scenario.estimator.kind in ("euler_loop", "euler_stamp")
    )


def _address(array: np.ndarray, dtype: type, writeable: bool = False) -> int:
    if array.dtype != dtype or not array.flags.c_contiguous:
        raise TypeError(f"compiled loop: need a C-contiguous {np.dtype(dtype)} array")
    if writeable and not array.flags.writeable:
        raise TypeError("compiled loop: need a writeable array")
    return array.ctypes.data


def controller_constants(scenario: Scenario) -> dict[str, Any]:
    """The controller's constants and Python callables as the C code takes them (also what its
    ``probe_law`` / ``probe_wheels`` take, for the parity tests)."""
    c = scenario.controller
    params = blf_params_for(scenario)
    g, V = params.geometry, params.speed_mps
    delta2 = params.delta * params.delta
    return {
        "V": V, "tx": float(scenario.target.x_m), "ty": float(scenario.target.y_m),
        "r_a": g.r_a, "k": g.k, "q_d": g.q_d, "k_r_a": g.k * g.r_a, "atan_beta": g.atan_beta,
        "r_d": g.r_d, "delta2": delta2, "floor_": params.barrier_floor * delta2,
        "kappa": params.kappa, "kV": g.k * V, "wheel_base": WHEEL_BASE_M,
        "unit_mps": SPEED_UNIT_MPS, "max_units": MAX_SPEED_UNITS,
        "stale_after_ns": round(c.stale_after_s * NS_PER_S),
        "frame_clock": int(c.range_rate_clock == "frame"), "ccw": int(c.direction == "ccw"),
        "hypot": math.hypot, "arctan": np.arctan, "log": np.log,
    }  # fmt: skip


def _config(
    plant: Plant, scenario: Scenario, schedule: tuple[np.ndarray, ...], frame_for_tick: np.ndarray,
    units: tuple[np.ndarray, np.ndarray], keep: list[np.ndarray]
) -> dict[str, Any]:
    """The C loop's configuration: constants, and the addresses of arrays kept alive in ``keep``."""
    times, kinds, indices, nsteps = (np.ascontiguousarray(a, dtype=np.int64) for a in schedule)
    frame_for_tick = np.ascontiguousarray(frame_for_tick, dtype=np.int64)
    mocap, raw = plant.mocap, plant.physics.raw_handles()
    n = mocap.frame_count
    capture = {name: np.zeros(n, dtype=np.float64) for name in ("cap_x", "cap_y", "cap_yaw")}
    capture |= {name: np.zeros(n, dtype=np.uint8) for name in ("cap_valid", "cap_present")}
    lost = np.ascontiguousarray(mocap.lost_mask).view(np.uint8)
    seen = np.ascontiguousarray(raw.warnings_seen, dtype=np.int32)
    keep += [times, kinds, indices, nsteps, frame_for_tick, lost, seen, *capture.values(), *units]
    config: dict[str, Any] = {
        "n_events": int(times.size), "nsteps": nsteps.ctypes.data, "times": times.ctypes.data,
        "kinds": kinds.ctypes.data, "indices": indices.ctypes.data,
        "frame_for_tick": frame_for_tick.ctypes.data,
        "noise": _address(mocap.noise_table, np.float64), "lost": lost.ctypes.data,
        "period_ns": mocap.period_ns, "latency_ns": mocap.latency_ns, "frame_count": n,
        **{name: array.ctypes.data for name, array in capture.items()},
        "mj_step": mj_step_address(), "model": raw.model_address, "data": raw.data_address,
        "qfree": _address(raw.qfree, np.float64), "qvel": _address(raw.qvel, np.float64),
        "ctrl": _address(raw.ctrl, np.float64, writeable=True),
        "left_dof": raw.left_dof, "right_dof": raw.right_dof,
        "act_left": raw.left_actuator, "act_right": raw.right_actuator,
        "wheel_radius": raw.wheel_radius_m,
        "warn_base": raw.warning_counts.ctypes.data, "warn_stride": raw.warning_counts.strides[0],
        "warn_count": raw.warning_counts.size, "warn_seen": seen.ctypes.data,
        **controller_constants(scenario), "done": 0,
    }  # fmt: skip
    if raw.warning_counts.dtype != np.int32:
        raise TypeError("compiled loop: MuJoCo's warning counters are not int32")
    return config


def _trace_addresses(writer: TraceWriter, units: tuple[np.ndarray, np.ndarray]) -> dict[str, int]:
    cols = writer.trace.columns
    names = {
        "t_ns": "t_ns", "loop_period": "loop_period_s", "x": "x_m", "y": "y_m",
        "heading": "heading_rad", "wl": "wheel_left_mps", "wr": "wheel_right_mps",
        "range_meas": "range_meas_m", "rdot": "range_rate_est_mps",
        "turn": "turn_rate_cmd_radps", "eta": "eta", "cmd_l": "wheel_left_cmd_mps",
        "cmd_r": "wheel_right_cmd_mps", "inside": "inside_aux", "breach": "barrier_breach",
        "frame_lost": "frame_lost", "stale": "stale", "saturated": "saturated",
    }  # fmt: skip
    out = {key: _address(cols[name], cols[name].dtype.type, writeable=True)
           for key, name in names.items()}
    out["units_l"], out["units_r"] = (u.ctypes.data for u in units)
    return out


def run_compiled(
    plant: Plant,
    scenario: Scenario,
    schedule: tuple[np.ndarray, ...],
    frame_for_tick: np.ndarray,
    writer: TraceWriter,
    interrupt: DeferredInterrupt,
) -> None:
    """``loop._closed_loop`` in compiled code (see the module docstring); ``plant.now_ns`` and
    ``plant.steps`` are brought up to date when it ends, also when it raises."""
    if not available():
        raise RuntimeError("the compiled loop is not available (see compiled_loop.available)")
    ticks = writer.trace.capacity
    units = (np.zeros(ticks, dtype=np.int32), np.zeros(ticks, dtype=np.int32))
    keep: list[np.ndarray] = []
    config = _config(plant, scenario, schedule, frame_for_tick, units, keep)
    config |= _trace_addresses(writer, units)
    loop = Loop(config)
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
                _raise_law_input(scenario, loop)
    finally:
        plant.steps = start_steps + loop.done
        plant.now_ns += loop.done * plant.step_ns


def _raise_law_input(scenario: Scenario, loop: Any) -> None:
    """The error the Python controller raises for the tick the C code refused."""
    params = blf_params_for(scenario)
    blf_range_only_scalar(loop.fail_r, loop.fail_rdot, params)
    unicycle_to_wheels(scenario.robot.speed_mps, loop.fail_omega)
    raise RuntimeError(f"compiled loop refused r = {loop.fail_r}, rdot = {loop.fail_rdot}")
