"""The controller a lab script runs each tick: measurement -> range, range-rate -> law -> wheels.

Shared by the offline twin (``loop``) and the lab runner (``lab.runner``), so a dry-run exercises
the same code. Per tick:

1. If the newest MoCap frame is new and valid, update r and rdot (``estimator``; T is the measured
   loop time as in the paper, or the MoCap frame timestamps with ``estimator.kind =
   "euler_stamp"``, which removes the aliasing of the loop-time difference when the MoCap rate is
   not a whole multiple of the loop rate; or a filter, or range from a ranging radio:
   ``range_pipeline``), and evaluate the scenario's law (``twin.law``, docs/laws.md) on a
   ``Measurement``: the BLF law in range-only form (or from the measured bearing,
   ``bearing_source = "true"``), the Cao et al. baseline, or a user's ``module:attribute``, every
   one through the law interface (``BoundLaw.evaluate``).
2. If the frame is lost (NaN) or not new, hold the previous command.
3. Watchdog: if no valid frame has arrived for ``stale_after_s`` (or, with a ranging radio, no
   reading for ``ranging.stale_after_s`` after its first), command both wheels to zero; resume
   with a fresh range-rate (rdot = 0) when frames (readings) return.
4. Wheel command V +- Omega d_w / 2 in integer Khepera speed units, clamped (``drive``).

Before the first valid frame (and, with a ranging radio, its first reading) the robot is
commanded straight ahead at V (Omega = 0) and the law's diagnostics are NaN; a held command holds
them too. The law is built and ``reset()`` once per controller, that is once per run.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from twin.control.bearing import bearing_rad
from twin.controller.protocols import Estimator
from twin.controller.range_pipeline import make_estimator
from twin.law.binding import bind_law
from twin.law.record import Measurement, Neighbour
from twin.robot.drive import STOP, WheelCommand, unicycle_to_wheels
from twin.robot.mocap import MocapFrame
from twin.scenario import Scenario
from twin.units import NS_PER_S

_new = tuple.__new__
"""``_new(ControlStep, fields)`` builds the named tuple in C (its generated ``__new__`` is a Python
function; this runs every tick)."""


class ControlStep(NamedTuple):
    """What one controller tick computed and sent."""

    range_meas_m: float
    range_rate_est_mps: float
    period_s: float
    turn_rate_radps: float
    eta: float
    inside_aux: bool
    barrier_breach: bool
    frame_lost: bool
    watchdog: bool
    command: WheelCommand
    diagnostics: tuple[float, ...] = ()
    """The law's diagnostic values, in its declared order (the trace columns ``law_<name>``)."""


class CircumnavigationController:
    """Estimator + law + watchdog + wheel conversion, on the controller's own clock [ns]."""

    def __init__(self, scenario: Scenario) -> None:
        c = scenario.controller
        self.speed_mps = scenario.robot.speed_mps
        self.stale_after_ns = round(c.stale_after_s * NS_PER_S)
        self.estimator: Estimator = make_estimator(scenario)
        self._await_range = scenario.ranging.radio  # until the radio's first reading arrives
        self.radio_stale_ns = (round(scenario.ranging.stale_after_s * NS_PER_S)
                               if scenario.ranging.radio else None)
        self.law = bind_law(scenario)
        self.law.reset()
        self.use_bearing = c.bearing_source == "true"
        self.target_xy = (scenario.target.x_m, scenario.target.y_m)
        self._record = (self.speed_mps, scenario.circles, c.direction, self.law.params)
        self._last_frame_number = -1
        self._last_valid_ns = 0
        self._last_tick_s = math.nan
        self._watchdog = False
        self._held = (math.nan, math.nan, 0.0, math.nan, False, False)
        self._diagnostics = self.law.nan_diagnostics
        self._command = unicycle_to_wheels(self.speed_mps, 0.0)
        self._omega = 0.0
        self.neighbours: tuple[Neighbour, ...] = ()
        """What the law's ``m.neighbours`` holds at the next tick: the fleet loop sets it before
        each tick where the scenario shares neighbours (docs/fleet.md); empty otherwise."""

    def bearing(self, frame: MocapFrame) -> float:
        """Measured bearing theta = (yaw - LoS angle) mod 2 pi [rad] of a frame, to the frame's
        measured target where finite (a target the MoCap tracks), else to the scenario's H."""
        if frame.target_x_m == frame.target_x_m:
            return bearing_rad(frame.yaw_rad, frame.x_m, frame.y_m, frame.target_x_m,
                               frame.target_y_m)
        return bearing_rad(frame.yaw_rad, frame.x_m, frame.y_m, *self.target_xy)

    def _radio_silent(self, now_ns: int) -> bool:
        """With a ranging radio: no reading for ``ranging.stale_after_s`` since its first one."""
        return (not self._await_range
                and now_ns - self.estimator.newest_arrival_ns > self.radio_stale_ns)

    @property
    def watchdog_active(self) -> bool:
        return self._watchdog

    def tick(self, now_ns: int, frame: MocapFrame | None) -> ControlStep:
        """One control tick at controller time ``now_ns`` with the newest frame (or None).

        Runs every tick of every run, so the fresh-frame path is written out in one function.
        """
        lost = False
        now_s = now_ns / NS_PER_S
        tick_period_s, self._last_tick_s = now_s - self._last_tick_s, now_s
        if self._await_range and frame is not None:
            if self.estimator.has_range(frame, now_ns):
                self._await_range = False
            else:
                frame = None  # no range yet: as before the first frame
        if frame is not None and frame.frame_number != self._last_frame_number:
            self._last_frame_number = frame.frame_number
            if frame.valid:
                self._last_valid_ns = frame.arrival_ns
                if self._watchdog:
                    self._watchdog = False
                    self.estimator.reset()
                est = self.estimator
                r, rdot, period, reading = est.update_frame(frame, now_ns)
                bearing = self.bearing(frame) if self.use_bearing else math.nan
                m = _new(Measurement, (now_s, tick_period_s, r, rdot, bearing, *self._record,
                                       est.reading_time_s, est.reading_arrival_s, self.neighbours))
                omega, eta, inside, breach, self._diagnostics = self.law.evaluate(m)
                self._held = (reading, rdot, period, eta, inside, breach)
                self._command = unicycle_to_wheels(self.speed_mps, omega)
                self._omega = omega
            else:
                lost = True
        if now_ns - self._last_valid_ns > self.stale_after_ns or (
                self.radio_stale_ns is not None and self._radio_silent(now_ns)):
            self._watchdog = True
        r, rdot, period, eta, inside, breach = self._held
        diagnostics = self._diagnostics
        if self._watchdog:
            return _new(ControlStep,
                        (r, rdot, period, 0.0, eta, inside, breach, lost, True, STOP, diagnostics))
        return _new(
            ControlStep,
            (r, rdot, period, self._omega, eta, inside, breach, lost, False, self._command,
             diagnostics),
        )
