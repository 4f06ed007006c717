"""The controller a lab script runs each tick: measurement -> range, range-rate -> law -> wheels.

Shared by the offline twin (``loop``) and the lab runner (``lab.runner``), so a dry-run exercises
the same code. Per tick:

1. If the newest MoCap frame is new and valid, update r and rdot (``estimator``; T is the measured
   loop time as in the paper, or the MoCap frame timestamps with ``estimator.kind =
   "euler_stamp"``, which removes the aliasing of the loop-time difference when the MoCap rate is
   not a whole multiple of the loop rate; or a filter, or range from a ranging radio:
   ``range_pipeline``), and evaluate the
   law: the BLF law in range-only form (or from the measured bearing, ``bearing_source = "true"``),
   or the Cao et al. baseline. Omega = 0 inside the auxiliary circle.
2. If the frame is lost (NaN) or not new, hold the previous command.
3. Watchdog: if no valid frame has arrived for ``stale_after_s``, command both wheels to zero;
   resume with a fresh range-rate (rdot = 0) when frames return.
4. Wheel command V +- Omega d_w / 2 in integer Khepera speed units, clamped (``drive``).

Before the first valid frame (and, with a ranging radio, its first reading) the robot is commanded
straight ahead at V (Omega = 0).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from twin.control.laws import (
    BLFParams,
    blf_range_only_scalar,
    blf_turn_rate,
    cao_turn_rate,
    cao_turn_rate_from_bearing,
)
from twin.controller.range_pipeline import make_estimator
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


class TurnRateLaw:
    """The scenario's law on measured quantities; returns (Omega, eta, inside_aux, breach)."""

    def __init__(self, scenario: Scenario) -> None:
        c = scenario.controller
        self.law = c.law
        self.use_bearing = c.bearing_source == "true"
        self.circles = scenario.circles
        self.speed_mps = scenario.robot.speed_mps
        self.direction = c.direction
        self.target_xy = (scenario.target.x_m, scenario.target.y_m)
        self.params = (
            BLFParams(scenario.circles, self.speed_mps, c.delta, c.kappa, c.direction)
            if c.law == "blf"
            else None
        )

    def bearing(self, frame: MocapFrame) -> float:
        los = math.atan2(self.target_xy[1] - frame.y_m, self.target_xy[0] - frame.x_m)
        return (frame.yaw_rad - los) % (2 * math.pi)

    def evaluate(self, r: float, rdot: float, frame: MocapFrame) -> tuple[float, float, bool, bool]:
        if self.law == "blf":
            if self.use_bearing:
                out = blf_turn_rate(r, self.bearing(frame), self.params)
            else:
                return blf_range_only_scalar(r, rdot, self.params)
        elif self.use_bearing:
            out = cao_turn_rate_from_bearing(
                r, self.bearing(frame), self.circles, self.speed_mps, self.direction
            )
        else:
            out = cao_turn_rate(r, rdot, self.circles, self.speed_mps, self.direction)
        return (
            float(out.turn_rate_radps),
            float(out.eta),
            bool(out.inside_aux),
            bool(out.barrier_breach),
        )


class CircumnavigationController:
    """Estimator + law + watchdog + wheel conversion, on the controller's own clock [ns]."""

    def __init__(self, scenario: Scenario) -> None:
        self.speed_mps = scenario.robot.speed_mps
        self.stale_after_ns = round(scenario.controller.stale_after_s * NS_PER_S)
        self.estimator = make_estimator(scenario)
        self._await_range = scenario.ranging.radio  # until the radio's first reading arrives
        self.law = TurnRateLaw(scenario)
        law = self.law
        self._blf_range_only = law.params if law.law == "blf" and not law.use_bearing else None
        self._last_frame_number = -1
        self._last_valid_ns = 0
        self._watchdog = False
        self._held = (math.nan, math.nan, 0.0, math.nan, False, False)
        self._command = unicycle_to_wheels(self.speed_mps, 0.0)
        self._omega = 0.0

    @property
    def watchdog_active(self) -> bool:
        return self._watchdog

    def tick(self, now_ns: int, frame: MocapFrame | None) -> ControlStep:
        """One control tick at controller time ``now_ns`` with the newest frame (or None).

        Runs every tick of every run, so the fresh-frame path is written out in one function.
        """
        lost = False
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
                r, rdot, period, reading = self.estimator.update_frame(frame, now_ns)
                if self._blf_range_only is not None:
                    omega, eta, inside, breach = blf_range_only_scalar(
                        r, rdot, self._blf_range_only
                    )
                else:
                    omega, eta, inside, breach = self.law.evaluate(r, rdot, frame)
                self._held = (reading, rdot, period, eta, inside, breach)
                self._command = unicycle_to_wheels(self.speed_mps, omega)
                self._omega = omega
            else:
                lost = True
        if now_ns - self._last_valid_ns > self.stale_after_ns:
            self._watchdog = True
        r, rdot, period, eta, inside, breach = self._held
        if self._watchdog:
            return _new(ControlStep, (r, rdot, period, 0.0, eta, inside, breach, lost, True, STOP))
        return _new(
            ControlStep,
            (r, rdot, period, self._omega, eta, inside, breach, lost, False, self._command),
        )
