"""The compiled loop's typed configuration: the seven groups ``_loop.Loop`` takes, in order.

Each named tuple's fields are ``_loop.LAYOUT[name]`` (``glue`` checks it at import); arrays are
taken by the C code through the buffer protocol with their lengths, the rest as C doubles,
int64s or Python callables. ``glue.configure`` fills them from the live objects.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class Schedule(NamedTuple):
    """Every event of the run (``loop_schedule``), int64, and each tick's frame (-1: none)."""

    times: np.ndarray
    kinds: np.ndarray
    indices: np.ndarray
    nsteps: np.ndarray
    frame_for_tick: np.ndarray


class MocapBuffers(NamedTuple):
    """The sensor's noise table and loss mask, its timing [ns], the 2 pi its yaw wraps by, and
    the buffers the C code captures frames into (one entry per frame)."""

    noise: np.ndarray
    lost: np.ndarray
    period_ns: int
    latency_ns: int
    two_pi: float
    cap_x: np.ndarray
    cap_y: np.ndarray
    cap_yaw: np.ndarray
    cap_valid: np.ndarray
    cap_present: np.ndarray


class PhysicsHandles(NamedTuple):
    """``KheperaPhysics.raw_handles()`` as the C code takes it."""

    mj_step: Any
    model: Any
    data: Any
    qfree: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    warnings: np.ndarray
    warnings_seen: np.ndarray
    left_dof: int
    right_dof: int
    act_left: int
    act_right: int
    wheel_radius: float


class ControllerConstants(NamedTuple):
    """The estimator's target [m] and clock, the watchdog's timeout [ns], ns per s, hypot."""

    tx: float
    ty: float
    frame_clock: int
    stale_after_ns: int
    ns_per_s: float
    hypot: Any


class LawConstants(NamedTuple):
    """The BLF law's constants (``BLFParams`` and its ``Geometry``) and numpy's arctan, log."""

    V: float
    r_a: float
    k: float
    q_d: float
    k_r_a: float
    atan_beta: float
    r_d: float
    delta2: float
    floor_: float
    kappa: float
    k_v: float
    ccw: int
    arctan: Any
    log: Any


class DriveConstants(NamedTuple):
    """The wheel conversion's speed [m/s], axle track [m], unit [m/s] and clamp [units], and
    the watchdog's stop command."""

    speed: float
    wheel_base: float
    unit_mps: float
    max_units: int
    stop_lu: int
    stop_ru: int
    stop_lm: float
    stop_rm: float
    stop_sat: int


TRACE_COLUMNS = {
    "t_ns": "t_ns", "loop_period": "loop_period_s", "x": "x_m", "y": "y_m",
    "heading": "heading_rad", "wl": "wheel_left_mps", "wr": "wheel_right_mps",
    "range_meas": "range_meas_m", "rdot": "range_rate_est_mps",
    "turn": "turn_rate_cmd_radps", "eta": "eta", "cmd_l": "wheel_left_cmd_mps",
    "cmd_r": "wheel_right_cmd_mps", "inside": "inside_aux", "breach": "barrier_breach",
    "frame_lost": "frame_lost", "stale": "stale", "saturated": "saturated",
}  # fmt: skip
"""The C code's name of each trace column it fills; then the two wheel-unit columns."""

TraceColumns = NamedTuple("TraceColumns", [(key, np.ndarray) for key in
                                           (*TRACE_COLUMNS, "units_l", "units_r")])

GROUPS = {"schedule": Schedule, "mocap": MocapBuffers, "physics": PhysicsHandles,
          "controller": ControllerConstants, "law": LawConstants, "drive": DriveConstants,
          "trace": TraceColumns}
"""The ``Loop``'s arguments in order; each named tuple's fields are ``LAYOUT[name]``."""
