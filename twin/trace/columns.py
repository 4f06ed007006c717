"""The run's trace: one row per controller tick in preallocated columns, plus timed events.

The trace is the only thing recorders see. The loop fills it; sinks (CSV, rerun, MCAP) receive it
in blocks as the run goes, so a crash loses at most one block (see ``BLOCK_S`` in ``trace_writer``).
Times are integer nanoseconds on the simulation clock (``t_ns``); ``t_s`` is the same in seconds.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class Column:
    """One trace column: name (unit in the suffix), numpy dtype and meaning."""

    name: str
    dtype: str
    description: str


COLUMNS: tuple[Column, ...] = (
    Column("t_ns", "int64", "controller tick time on the simulation clock [ns]"),
    Column("t_s", "float64", "controller tick time [s]"),
    Column("x_m", "float64", "true robot x in the world frame [m]"),
    Column("y_m", "float64", "true robot y in the world frame [m]"),
    Column("heading_rad", "float64", "true heading psi, anticlockwise from +x [rad]"),
    Column("range_m", "float64", "true range r to the target [m]"),
    Column("bearing_rad", "float64", "true bearing theta = psi - LoS angle, in [0, 2 pi) [rad]"),
    Column("range_meas_m", "float64", "newest range reading, MoCap or radio (NaN if none) [m]"),
    Column("range_rate_est_mps", "float64", "range rate the law got [m/s] (docs/laws.md)"),
    Column("loop_period_s", "float64", "measured controller period T [s]"),
    Column("turn_rate_cmd_radps", "float64", "turn-rate command Omega [rad/s]"),
    Column("wheel_left_cmd_mps", "float64", "left wheel command after units and clamp [m/s]"),
    Column("wheel_right_cmd_mps", "float64", "right wheel command after units and clamp [m/s]"),
    Column("wheel_left_mps", "float64", "actual left rim speed [m/s]"),
    Column("wheel_right_mps", "float64", "actual right rim speed [m/s]"),
    Column("eta", "float64", "eta(r, theta) as the controller computed it [-]"),
    Column("eta_true", "float64", "eta from the true range and bearing (NaN inside C_a) [-]"),
    Column("inside_aux", "bool", "controller believes r < r_a (Omega = 0)"),
    Column("saturated", "bool", "a wheel command hit the +-1200 unit clamp"),
    Column("frame_lost", "bool", "the newest MoCap frame at this tick was lost (NaN body)"),
    Column("stale", "bool", "the watchdog: no valid MoCap frame for stale_after_s (or radio "
           "reading for ranging.stale_after_s): wheels commanded to zero"),
    Column("barrier_breach", "bool", "eta >= delta in the controller (bounded fallback used)"),
    Column(
        "range_rate_true_mps",
        "float64",
        "true range-rate d|p - H|/dt = -v cos(theta) - (dH/dt . (p - H)) / r, v the mean of the "
        "actual rim speeds [m/s]",
    ),
    Column("target_x_m", "float64", "true target H x at the pose's physics step [m]"),
    Column("target_y_m", "float64", "true target H y at the pose's physics step [m]"),
)
COLUMN_NAMES: tuple[str, ...] = tuple(c.name for c in COLUMNS)

LAW_PREFIX = "law_"
"""A law's diagnostic ``h`` is the float64 trace column ``law_h``, after the columns above."""


def law_column(name: str) -> str:
    """The trace column of a law diagnostic: ``law_<name>``."""
    return LAW_PREFIX + name


def trace_columns(law_columns: tuple[str, ...] = ()) -> tuple[Column, ...]:
    """``COLUMNS`` and then one float64 column per law diagnostic name, in the law's order."""
    return COLUMNS + tuple(
        Column(law_column(n), "float64",
               f"the law's diagnostic {n!r} (NaN before the first valid frame) [law's unit]")
        for n in law_columns
    )

EVENT_KINDS: tuple[str, ...] = (
    "aux_entry",  # true range crossed r_a inwards
    "aux_exit",  # true range crossed r_a outwards
    "safety_breach",  # true range went below r_s
    "saturation",  # a wheel command started clipping (one event per clipped stretch)
    "stale_mocap",  # the newest MoCap frame was lost (NaN) or none arrived in time
    "watchdog_stop",  # no valid frame for stale_after_s: wheels commanded to zero
    "watchdog_resume",  # frames returned after a watchdog stop
    "barrier_breach",  # eta reached delta in the controller
    "error",  # the run failed (message says why)
)


@dataclass(frozen=True)
class Event:
    """Something that happened at one instant of simulation time."""

    t_ns: int
    kind: str
    message: str
    fields: Mapping[str, float] = field(default_factory=dict)

    @property
    def t_s(self) -> float:
        return self.t_ns * 1e-9


class Trace:
    """Preallocated trace columns; ``n`` rows are filled, ``capacity`` are reserved.

    ``law_columns``: the law's diagnostic names; each adds the column ``law_<name>``.
    """

    def __init__(self, capacity: int, law_columns: tuple[str, ...] = ()) -> None:
        self.capacity = int(capacity)
        self.law_columns = tuple(law_columns)
        self.columns: dict[str, np.ndarray] = {
            c.name: np.zeros(self.capacity, dtype=c.dtype) for c in trace_columns(self.law_columns)
        }
        self.n = 0
        self.events: list[Event] = []
        self._readonly: dict[str, np.ndarray] = {}
        for name, array in self.columns.items():
            view = array.view()
            view.flags.writeable = False
            self._readonly[name] = view

    def view(self, start: int = 0, stop: int | None = None) -> dict[str, np.ndarray]:
        """Read-only views of rows [start, stop) (stop defaults to the filled length)."""
        stop = self.n if stop is None else stop
        return {name: array[start:stop] for name, array in self._readonly.items()}

    def events_between(self, start_ns: int, stop_ns: int) -> list[Event]:
        """Events with start_ns <= t_ns < stop_ns."""
        return [e for e in self.events if start_ns <= e.t_ns < stop_ns]


@dataclass(frozen=True)
class RunInfo:
    """What a recorder needs to know before the first row arrives.

    ``scenario`` is the resolved scenario as a plain dict (the same content as scenario.toml in the
    run folder). ``geometry`` holds the drawable fixed things in metres: ``target_xy``,
    ``desired_m``, ``auxiliary_m``, ``safety_m``, ``body_radius_m``, ``wheel_limit_mps``.
    ``law_columns``: the law's diagnostic names in order; every block carries them as the
    float64 columns ``law_<name>`` (``law_column``), after ``COLUMNS``.
    """

    name: str
    seed: int
    duration_s: float
    scenario: Mapping[str, Any]
    geometry: Mapping[str, Any]
    recording_id: str
    law_columns: tuple[str, ...] = ()
    robots: tuple[str, ...] = ()
    """A fleet's robot names in order (docs/fleet.md); empty for one robot. A fleet's blocks say
    whose rows they carry (``TraceBlock.robot``)."""
    robot_law_columns: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """A fleet: each robot's law diagnostic names (its blocks carry those columns)."""


@dataclass(frozen=True)
class TraceBlock:
    """Rows [start, stop) of the trace and the events whose time falls in that block."""

    start: int
    stop: int
    columns: Mapping[str, np.ndarray]
    events: tuple[Event, ...]
    robot: str = ""
    """A fleet: the robot whose rows these are, or ``PAIRS`` for the robot-to-robot distances
    (columns ``PAIR_COLUMNS`` and one ``distance_<a>__<b>_m`` per pair); "" for one robot."""


PAIRS = "__pairs__"
"""``TraceBlock.robot`` of a fleet's robot-to-robot distance rows (docs/fleet.md)."""
PAIR_COLUMNS = ("t_ns", "t_s", "min_distance_m")
"""The pair block's first columns; then ``pair_column(a, b)`` for every pair a < b in file order."""


def pair_column(a: str, b: str) -> str:
    """The pair block's column of the centre distance between robots ``a`` and ``b`` [m]."""
    return f"distance_{a}__{b}_m"


class TraceSink(Protocol):
    """A consumer of the trace as the run goes (CSV, rerun, MCAP, ...).

    ``open`` is called once before the first block, ``write`` once per block in time order, and
    ``close`` exactly once, also when the run fails (then ``summary['status'] == 'error'``).
    A sink must leave a readable file after every ``write`` (flush), so SIGKILL loses at most
    the block being written.
    """

    def open(self, info: RunInfo) -> None: ...

    def write(self, block: TraceBlock) -> None: ...

    def close(self, summary: Mapping[str, Any] | None) -> None: ...
