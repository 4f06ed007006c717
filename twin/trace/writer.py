"""Fills a ``Trace`` tick by tick and feeds the sinks in blocks; flag edges become events.

Per tick the loop hands over only what it measured (true pose, wheel speeds, the controller's
``ControlStep``); everything derived is computed per block, vectorised:

    target_x_m, target_y_m  H at the physics step of the pose (``target_path``; moving or not)
    range_m      r = |p - H| (element-wise ``math.hypot``, as the estimator computes it)
    bearing_rad  theta = (psi - atan2(H_y - y, H_x - x)) mod 2 pi
    eta_true     eta(r, theta) in the controller's frame (NaN inside C_a)
    range_rate_true_mps  rdot = -v cos(theta) - dH/dt . (p - H) / r, v = (v_left + v_right) / 2
                 the rim speeds (the second term zero for a still target)

and the rows where one of the six flags (inside C_a, inside C_s, saturated, barrier breach,
frame lost, watchdog) changes become events, in row order and, within a row, in that flag order.
A tick costs one tuple; ``flush`` (every ``BLOCK_S`` of simulated time) does the rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from twin.control.phi import eta
from twin.controller.controller import ControlStep
from twin.robot.drive import WheelCommand
from twin.scenario import Scenario
from twin.scenario.target_motion import target_path
from twin.trace.columns import LAW_PREFIX, Event, Trace, TraceBlock, TraceSink, law_column
from twin.trace.geometry import frame_bearing, hypot
from twin.units import NS_PER_S

BLOCK_S = 2.0
"""Simulated time between flushes to the sinks offline [s]: a crash loses at most this much
(about 10 ms of wall time at the twin's speed). Each flush costs a fixed ~60 us of numpy calls
and per-sink work, so shorter blocks make the loop measurably slower."""

LAB_BLOCK_S = 0.5
"""The same for a real-time lab run, where a block is that much wall time [s]."""

PENDING_COLUMNS = (
    "t_ns", "loop_period_s", "x_m", "y_m", "heading_rad", "wheel_left_mps", "wheel_right_mps",
    "range_meas_m", "range_rate_est_mps", "_period", "turn_rate_cmd_radps", "eta", "inside_aux",
    "barrier_breach", "frame_lost", "stale", "wheel_left_cmd_mps", "wheel_right_cmd_mps",
    "saturated",
)  # fmt: skip
"""What ``TraceWriter.row`` keeps per tick, in tuple order (``_period`` is the estimator's T,
which the trace does not keep: ``loop_period_s`` is the tick-to-tick time); the law's diagnostics
follow, one per ``law_<name>`` column."""

_COPIED = tuple(
    (i, name) for i, name in enumerate(PENDING_COLUMNS) if name not in ("t_ns", "_period")
)
_FLAG_NAMES = ("inside", "breach_rs", "saturated", "barrier", "lost", "watchdog")
_FLAG_COLUMNS = ("saturated", "barrier_breach", "frame_lost", "stale")  # the last four flags


def column_step(
    cols: dict[str, np.ndarray], units_left: np.ndarray, units_right: np.ndarray
) -> Callable[[int], ControlStep]:
    """Row k's ``ControlStep`` rebuilt from filled trace columns and the commanded wheel units
    (for ``settle_filled``; called only for rows with a flag edge). The estimator's T is not in
    the trace and comes back as NaN; no event uses it."""
    law = [array for name, array in cols.items() if name.startswith(LAW_PREFIX)]

    def step_at(k: int) -> ControlStep:
        command = WheelCommand(
            int(units_left[k]),
            int(units_right[k]),
            float(cols["wheel_left_cmd_mps"][k]),
            float(cols["wheel_right_cmd_mps"][k]),
            bool(cols["saturated"][k]),
        )
        return ControlStep(
            float(cols["range_meas_m"][k]),
            float(cols["range_rate_est_mps"][k]),
            math.nan,
            float(cols["turn_rate_cmd_radps"][k]),
            float(cols["eta"][k]),
            bool(cols["inside_aux"][k]),
            bool(cols["barrier_breach"][k]),
            bool(cols["frame_lost"][k]),
            bool(cols["stale"][k]),
            command,
            tuple(float(a[k]) for a in law),
        )

    return step_at


_WATCHDOG_EVENTS = {
    False: (("watchdog_stop", "no valid MoCap frame for stale_after_s: wheels stopped"),
            ("watchdog_resume", "MoCap frames back: control resumed")),
    True: (("watchdog_stop", "no valid MoCap frame for stale_after_s, or no radio reading for "
                             "ranging.stale_after_s: wheels stopped"),
           ("watchdog_resume", "MoCap frames and radio readings back: control resumed")),
}
"""(stop, resume) events of the watchdog, by whether a ranging radio is in the loop."""


class TraceWriter:
    """Fills the trace row by row, turns flag edges into events, and feeds the sinks in blocks
    of ``block_s`` simulated seconds [s]."""

    def __init__(
        self,
        scenario: Scenario,
        trace: Trace,
        sinks: Sequence[TraceSink],
        block_s: float = BLOCK_S,
    ) -> None:
        self.scenario, self.trace, self.sinks = scenario, trace, list(sinks)
        self.r_a, self.r_s = scenario.circles.auxiliary_m, scenario.circles.safety_m
        self.hx, self.hy = scenario.target.x_m, scenario.target.y_m
        self.target = target_path(scenario)
        self.step_ns = scenario.physics.timestep_ns
        self.block_ns = round(block_s * NS_PER_S)
        self.next_flush_ns = self.block_ns
        self._flushed_rows = 0
        self._flushed_ns = 0
        self._settled_rows = 0
        self._flags = dict.fromkeys(_FLAG_NAMES, False)
        self._last_flags = np.zeros(6, dtype=bool)
        self._cols = trace.columns
        self._law_copied = tuple(
            (len(PENDING_COLUMNS) + j, law_column(n)) for j, n in enumerate(trace.law_columns)
        )
        self._pending: list[tuple] = []
        self._steps: list[ControlStep] = []
        self.last_t_ns = 0
        self.mirror = 1.0 if scenario.controller.direction == "cw" else -1.0
        self._watchdog_events = _WATCHDOG_EVENTS[scenario.ranging.radio]

    def row(
        self,
        k: int,
        t_ns: int,
        period_s: float,
        pose: tuple[float, float, float],
        wheels: tuple[float, float],
        step: ControlStep,
    ) -> None:
        """Row k at tick time ``t_ns`` [ns]: ``period_s`` since the previous tick [s], the true
        ``pose`` (x [m], y [m], heading [rad]), actual rim ``wheels`` [m/s] and the tick's step."""
        cmd = step.command
        self._pending.append(
            (t_ns, period_s, *pose, *wheels, *step[:9], cmd.left_mps, cmd.right_mps, cmd.saturated,
             *step.diagnostics)
        )
        self._steps.append(step)
        self.trace.n = k + 1
        self.last_t_ns = t_ns
        if t_ns >= self.next_flush_ns:
            self.flush()

    def add_event(self, event: Event) -> None:
        """An event from outside the rows (an error): after the events of every row so far."""
        self._settle()
        self.trace.events.append(event)

    def _settle(self) -> None:
        """Move the pending rows into the trace columns, then derive their columns and events."""
        start, stop = self._settled_rows, self.trace.n
        if stop <= start:
            return
        table = np.array(self._pending, dtype=np.float64)
        steps, self._pending, self._steps = self._steps, [], []
        cols = self._cols
        cols["t_ns"][start:stop] = table[:, 0]
        for i, name in _COPIED + self._law_copied:
            cols[name][start:stop] = table[:, i]
        self._derive(stop, lambda k: steps[k - start])

    def settle_filled(self, stop: int, step_at: Callable[[int], ControlStep]) -> None:
        """Rows up to ``stop`` whose measured columns are already in the trace (the compiled
        loop): derive the rest and their events; ``step_at(k)`` is row k's
        ``ControlStep`` (``column_step``)."""
        self.trace.n = stop
        self._derive(stop, step_at)

    def _derive(self, stop: int, step_at: Callable[[int], ControlStep]) -> None:
        start = self._settled_rows
        if stop <= start:
            return
        cols, s = self._cols, slice(start, stop)
        cols["t_s"][s] = cols["t_ns"][s] / NS_PER_S
        x, y = cols["x_m"][s], cols["y_m"][s]
        hx, hy, hv = self._target_at(cols["t_ns"][s])
        cols["target_x_m"][s] = hx
        cols["target_y_m"][s] = hy
        r = hypot(x - hx, y - hy)
        bearing = frame_bearing(x, y, cols["heading_rad"][s], hx, hy)
        cols["range_m"][s] = r
        cols["bearing_rad"][s] = bearing
        cols["eta_true"][s] = eta(r, bearing * self.mirror, self.scenario.circles)
        speed = 0.5 * (cols["wheel_left_mps"][s] + cols["wheel_right_mps"][s])
        rate = -speed * np.cos(bearing)
        if hv is not None:  # the target's own motion: - dH/dt . (p - H) / r
            rate = rate - (hv[:, 0] * (x - hx) + hv[:, 1] * (y - hy)) / r
        cols["range_rate_true_mps"][s] = rate
        flags = np.empty((stop - start + 1, 6), dtype=bool)
        flags[0] = self._last_flags
        np.less(r, self.r_a, out=flags[1:, 0])
        np.less(r, self.r_s, out=flags[1:, 1])
        for j, name in enumerate(_FLAG_COLUMNS, start=2):
            flags[1:, j] = cols[name][s]
        self._last_flags = flags[-1].copy()
        changed = np.flatnonzero((flags[1:] != flags[:-1]).any(axis=1))
        if changed.size:
            t_ns = cols["t_ns"][s]
            for k in changed.tolist():
                self._events(int(t_ns[k]), float(r[k]), step_at(start + k))
        self._settled_rows = stop

    def _target_at(self, t_ns: np.ndarray):
        """H at the physics step each row's pose is from, (t_ns // step) step [ns]: (x, y) [m]
        and dH/dt (n, 2) [m/s], or the scenario's scalars and None for a target that does not
        move (the numbers of a still target exactly as before)."""
        if not self.target.moving:
            return self.hx, self.hy, None
        t_s = (t_ns // self.step_ns * self.step_ns) / NS_PER_S
        h = self.target.positions(t_s)
        return h[:, 0], h[:, 1], self.target.velocities(t_s)

    def _edge(
        self,
        name: str,
        value: bool,
        t_ns: int,
        on: tuple[str, str] | None,
        off: tuple[str, str] | None = None,
        fields: dict | None = None,
    ) -> None:
        if value == self._flags[name]:
            return
        self._flags[name] = value
        spec = on if value else off
        if spec is not None:
            self.trace.events.append(Event(t_ns, spec[0], spec[1], fields or {}))

    def _events(self, t_ns: int, r: float, step: ControlStep) -> None:
        """The events of one row whose flags changed (one per flag edge, fixed order)."""
        f = {"range_m": r}
        self._edge(
            "inside",
            r < self.r_a,
            t_ns,
            ("aux_entry", f"entered C_a at r = {r:.4f} m"),
            ("aux_exit", f"left C_a at r = {r:.4f} m"),
            f,
        )
        self._edge(
            "breach_rs",
            r < self.r_s,
            t_ns,
            ("safety_breach", f"inside the safety circle: r = {r:.4f} m < r_s"),
            None,
            f,
        )
        cmd = step.command
        self._edge(
            "saturated",
            cmd.saturated,
            t_ns,
            ("saturation", f"wheel command clamped (units {cmd.left_units}, {cmd.right_units})"),
        )
        self._edge(
            "barrier",
            step.barrier_breach,
            t_ns,
            ("barrier_breach", f"eta = {step.eta:.4f} reached delta (bounded fallback)"),
        )
        self._edge("lost", step.frame_lost, t_ns, ("stale_mocap", "MoCap frame lost (NaN body)"))
        self._edge("watchdog", step.watchdog, t_ns, *self._watchdog_events)

    def flush(self, final: bool = False) -> None:
        """Send rows and events since the last flush to every sink.

        A block holds the events up to its last row; the ``final`` flush also sends the events
        stamped after the last tick (an error found while stepping towards the next one).
        """
        self._settle()
        start, stop = self._flushed_rows, self.trace.n
        end_ns = int(self._cols["t_ns"][stop - 1]) + 1 if stop else 0
        if final and self.trace.events:
            end_ns = max(end_ns, max(e.t_ns for e in self.trace.events) + 1)
        events = tuple(self.trace.events_between(self._flushed_ns, end_ns))
        if stop > start or events:
            block = TraceBlock(start, stop, self.trace.view(start, stop), events)
            for sink in self.sinks:
                sink.write(block)
        self._flushed_rows, self._flushed_ns = stop, end_ns
        self.next_flush_ns = end_ns - 1 + self.block_ns
