"""Cao et al.'s baseline turn-rate law (eq. control_old), the paper's comparison.

    Omega = k [-V q(r)/r - rdot] for r >= r_a, else 0        (q(r) = sqrt(r^2 - r_a^2))

No barrier and no safety guarantee. |rdot| > V is clipped to +-V and flagged as in ``control.blf``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twin.control.circles import Circles
from twin.control.inputs import (
    finite_array,
    is_scalar,
    require_direction,
    require_finite,
    require_positive,
)
from twin.control.law_output import NP_FALSE, NP_TRUE, LawOutput
from twin.control.phi import geometry


def cao_turn_rate(
    r: Any, rdot: Any, circles: Circles, speed_mps: float, direction: str = "cw"
) -> LawOutput:
    """Cao et al.'s baseline (eq. control_old): Omega = k [-V q(r)/r - rdot] for r >= r_a [rad/s].

    r: range [m]; rdot: range rate [m/s], clipped to [-V, V]; CCW: Omega = -(same).
    No barrier, no safety guarantee; eta is NaN.
    """
    g = geometry(circles)
    require_positive("speed_mps", speed_mps)
    sign = 1.0 if require_direction(direction) == "cw" else -1.0
    V = float(speed_mps)
    if is_scalar(r) and is_scalar(rdot):
        require_finite("r", r)
        require_finite("rdot", rdot)
        clipped = abs(rdot) > V
        rd = (V if rdot > 0 else -V) if clipped else float(rdot)
        flag = NP_TRUE if clipped else NP_FALSE
        if r < g.r_a:
            return LawOutput(0.0, math.nan, NP_TRUE, NP_FALSE, flag)
        q = math.sqrt(max(r * r - g.r_a * g.r_a, 0.0))
        omega = g.k * (-V * q / r - rd)
        return LawOutput(sign * omega, math.nan, NP_FALSE, NP_FALSE, flag)
    r, rdot = np.broadcast_arrays(finite_array("r", r), finite_array("rdot", rdot))
    clipped = np.abs(rdot) > V
    rd = np.clip(rdot, -V, V)
    inside = r < g.r_a
    safe_r = np.where(inside, g.r_a, r)
    q = np.sqrt(np.maximum(safe_r * safe_r - g.r_a * g.r_a, 0.0))
    omega = g.k * (-V * q / safe_r - rd)
    nan = np.full(r.shape, np.nan)
    return LawOutput(np.where(inside, 0.0, sign * omega), nan, inside, np.zeros(r.shape, bool),
                     clipped)


def cao_turn_rate_from_bearing(
    r: Any, theta: Any, circles: Circles, speed_mps: float, direction: str = "cw"
) -> LawOutput:
    """Cao et al.'s law fed with the exact range rate rdot = -V cos(theta) [rad/s].

    theta: true bearing [rad]; the mirror keeps rdot, so CCW is again -(CW law).
    """
    if is_scalar(theta):
        require_finite("theta", theta)
        rdot = -float(speed_mps) * math.cos(theta)
    else:
        rdot = -float(speed_mps) * np.cos(finite_array("theta", theta))
    return cao_turn_rate(r, rdot, circles, speed_mps, direction)  # |V cos| <= V: never clipped
