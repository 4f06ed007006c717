"""Lab interlocks and the loop's own timing: geofence, wheel clamp, tick lateness."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.robot.drive import WheelCommand, from_speed_units
from twin.robot.mocap import MocapFrame
from twin.scenario import Scenario


class Geofence:
    """Stop when the measured range leaves [r_s + margin, arena radius] around the target: the
    target as the frames measure it where the MoCap tracks it (``--target-body``; the newest
    measured position while its body is occluded), else the scenario's H."""

    def __init__(self, scenario: Scenario) -> None:
        self.hx, self.hy = scenario.target.x_m, scenario.target.y_m
        self.inner_m = scenario.circles.safety_m + scenario.lab.geofence_margin_m
        self.outer_m = scenario.lab.arena_radius_m

    def violation(self, frame: MocapFrame | None) -> str | None:
        """Why ``frame`` is outside the fence, or None."""
        if frame is None or not frame.valid:
            return None
        if math.isfinite(frame.target_x_m) and math.isfinite(frame.target_y_m):
            self.hx, self.hy = frame.target_x_m, frame.target_y_m
        r = math.hypot(frame.x_m - self.hx, frame.y_m - self.hy)
        if r < self.inner_m:
            return f"geofence: range {r:.4f} m < r_s + margin = {self.inner_m:.4f} m"
        if r > self.outer_m:
            return f"geofence: range {r:.4f} m > arena radius {self.outer_m:.4f} m"
        return None


def clamp_command(command: WheelCommand, max_units: int) -> WheelCommand:
    """Clamp both wheels to +-max_units [speed units]; ``saturated`` set when it acted."""
    left = max(-max_units, min(max_units, command.left_units))
    right = max(-max_units, min(max_units, command.right_units))
    if (left, right) == (command.left_units, command.right_units):
        return command
    return WheelCommand(left, right, from_speed_units(left), from_speed_units(right), True)


@dataclass
class LoopTiming:
    """The loop's own timing: lateness of each tick after its deadline, periods, robot RTT,
    the gaps between wheel commands, and how far the run ended after its own deadline.

    robot_timeout_s: the on-robot command timeout set at connect [s] (None: not set yet); a
    gap between two ``D`` commands longer than it means the robot's timeout fired (the robot
    stops when no ``D`` arrives in time: docs/robot-protocol.md).
    """

    period_s: float
    late_threshold_s: float
    robot_timeout_s: float | None = None
    lateness_s: list[float] = field(default_factory=list)
    rtt_s: list[float] = field(default_factory=list)
    skipped_ticks: int = 0
    command_gap_max_s: float = 0.0
    robot_timeout_gaps: int = 0
    overrun_s: float | None = None
    _last_send_s: float | None = None

    def command_sent(self, t_s: float) -> None:
        """A ``D`` went out at ``t_s`` [s]: the gap since the previous one is measured."""
        if self._last_send_s is not None:
            gap = t_s - self._last_send_s
            self.command_gap_max_s = max(self.command_gap_max_s, gap)
            if self.robot_timeout_s is not None and gap > self.robot_timeout_s:
                self.robot_timeout_gaps += 1
        self._last_send_s = t_s

    def degradation(self) -> list[str]:
        """Why the run was not the run it set out to be (empty: it was): skipped ticks, the
        robot's timeout firing between two commands, an end later than its deadline + T_c."""
        reasons = []
        if self.skipped_ticks:
            reasons.append(f"{self.skipped_ticks} ticks skipped (deadlines missed by more "
                           "than a period)")
        if self.robot_timeout_gaps:
            reasons.append(f"the robot's command timeout ({self.robot_timeout_s:g} s) fired "
                           f"{self.robot_timeout_gaps} times: longest gap between wheel "
                           f"commands {self.command_gap_max_s:.3f} s")
        if self.overrun_s is not None and self.overrun_s > self.period_s:
            reasons.append(f"the run ended {self.overrun_s:.3f} s after its deadline")
        return reasons

    def report(self) -> dict[str, Any]:
        late = np.asarray(self.lateness_s)
        rtt = np.asarray(self.rtt_s)
        return {
            "tick_period_s": self.period_s,
            "tick_late_mean_s": float(late.mean()) if late.size else None,
            "tick_late_max_s": float(late.max()) if late.size else None,
            "tick_jitter_s": float(late.std()) if late.size else None,
            "late_ticks": int(np.count_nonzero(late > self.late_threshold_s)),
            "late_threshold_s": self.late_threshold_s,
            "skipped_ticks": self.skipped_ticks,
            "command_gap_max_s": self.command_gap_max_s,
            "robot_timeout_s": self.robot_timeout_s,
            "robot_timeout_gaps": self.robot_timeout_gaps,
            "overrun_s": self.overrun_s,
            "robot_rtt_mean_s": float(rtt.mean()) if rtt.size else None,
            "robot_rtt_max_s": float(rtt.max()) if rtt.size else None,
        }
