"""From a unicycle command to Khepera IV wheel commands, and the command link's latency.

V_r = V + Omega d_w / 2, V_l = V - Omega d_w / 2 [m/s] (the seed paper), then integer speed units
of 0.6781 mm/s (libkhepera), clamped to +-1200 units (0.8137 m/s), as the lab script sends them;
``exact_wheels`` is the same without rounding or clamp (the ideal actuation of ``ideal = true``).
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

from twin.robot.hardware import MAX_SPEED_UNITS, SPEED_UNIT_MPS, WHEEL_BASE_M

_new = tuple.__new__
"""``_new(WheelCommand, fields)`` builds the named tuple in C (this runs every control tick)."""


class WheelCommand(NamedTuple):
    """Wheel set-points as sent to the robot (units) and what they mean at the rim [m/s]."""

    left_units: int
    right_units: int
    left_mps: float
    right_mps: float
    saturated: bool


def to_speed_units(speed_mps: float) -> tuple[int, bool]:
    """Rim speed [m/s] -> (integer speed units clamped to +-1200, whether the clamp acted)."""
    units = round(speed_mps / SPEED_UNIT_MPS)
    if units > MAX_SPEED_UNITS:
        return MAX_SPEED_UNITS, True
    if units < -MAX_SPEED_UNITS:
        return -MAX_SPEED_UNITS, True
    return units, False


def from_speed_units(units: int) -> float:
    """Speed units -> rim speed [m/s]."""
    return units * SPEED_UNIT_MPS


def wheel_command(units_left: int, units_right: int) -> WheelCommand:
    """A command given directly in speed units (clamped), e.g. from the robot protocol."""
    left, sat_l = to_speed_units(from_speed_units(units_left))
    right, sat_r = to_speed_units(from_speed_units(units_right))
    return WheelCommand(
        left, right, from_speed_units(left), from_speed_units(right), sat_l or sat_r
    )


def unicycle_to_wheels(speed_mps: float, turn_rate_radps: float) -> WheelCommand:
    """(V [m/s], Omega [rad/s]) -> clamped integer wheel command: V -+ Omega d_w / 2 per wheel
    through ``to_speed_units``."""
    half = 0.5 * turn_rate_radps * WHEEL_BASE_M
    left, left_clamped = to_speed_units(speed_mps - half)
    right, right_clamped = to_speed_units(speed_mps + half)
    fields = (left, right, from_speed_units(left), from_speed_units(right),
              left_clamped or right_clamped)
    return _new(WheelCommand, fields)


def exact_wheels(speed_mps: float, turn_rate_radps: float) -> WheelCommand:
    """(V [m/s], Omega [rad/s]) -> the exact wheel command of ideal actuation (``ideal = true``):
    rim speeds V -+ Omega d_w / 2 [m/s] unrounded and unclamped (the units fields are the
    nearest integers, unclamped, for the record; ``saturated`` is False)."""
    half = 0.5 * turn_rate_radps * WHEEL_BASE_M
    left, right = speed_mps - half, speed_mps + half
    return WheelCommand(round(left / SPEED_UNIT_MPS), round(right / SPEED_UNIT_MPS), left, right,
                        False)


STOP = WheelCommand(0, 0, 0.0, 0.0, False)


def due_ns(sent_ns, latency_ns: int, grid_ns: int):
    """When a command sent at ``sent_ns`` takes effect: sent + latency, rounded up to the physics
    step grid [ns]. Works on an int or an int64 array (a whole run's ticks at once)."""
    return -(-(sent_ns + latency_ns) // grid_ns) * grid_ns


class CommandLink:
    """A FIFO of wheel commands, each due ``latency_ns`` after it was sent (rounded up to the grid).

    Args:
        latency_ns: one-way latency PC -> robot [ns].
        grid_ns: the physics step; commands take effect on step boundaries [ns].
    """

    def __init__(self, latency_ns: int, grid_ns: int) -> None:
        self.latency_ns = int(latency_ns)
        self.grid_ns = int(grid_ns)
        self._queue: deque[tuple[int, float, float]] = deque()

    def send(self, t_ns: int, left_mps: float, right_mps: float) -> int:
        """Queue a command sent at ``t_ns``; returns the time it takes effect [ns]."""
        due = due_ns(t_ns, self.latency_ns, self.grid_ns)
        if self._queue and due < self._queue[-1][0]:
            due = self._queue[-1][0]
        self._queue.append((due, left_mps, right_mps))
        return due

    def next_due_ns(self) -> int | None:
        return self._queue[0][0] if self._queue else None

    def pop(self) -> tuple[int, float, float]:
        return self._queue.popleft()
