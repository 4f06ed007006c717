"""The paper's bearing theta: the heading psi measured from the line of sight robot -> target,

    theta = (psi - gamma) mod 2 pi,   gamma = atan2(H_y - y, H_x - x)   [rad],

and the one place an angle is wrapped to [0, 2 pi) (the controller's measured bearing, the
trace's true bearing, a scenario's initial bearing, the certificate's clockwise frame and the
reference model all call ``wrap_bearing``).
"""

from __future__ import annotations

import math
from typing import Any

TWO_PI = 2.0 * math.pi


def wrap_bearing(angle_rad: Any) -> Any:
    """``angle_rad`` mod 2 pi, in [0, 2 pi) [rad]; a float or a numpy array (Python's ``%`` and
    numpy's agree bit for bit: both take ``fmod`` and add 2 pi to a negative remainder)."""
    return angle_rad % TWO_PI


def bearing_rad(heading_rad: float, x_m: float, y_m: float, target_x_m: float,
                target_y_m: float) -> float:
    """theta of one pose: heading psi [rad] at (x_m, y_m) [m], target H at (target_x_m,
    target_y_m) [m]; in [0, 2 pi) [rad]."""
    return wrap_bearing(heading_rad - math.atan2(target_y_m - y_m, target_x_m - x_m))
