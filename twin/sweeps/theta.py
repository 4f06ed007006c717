"""The set Theta of initial conditions the paper certifies, on a plotting grid.

Theta = {(r, theta) : r >= r_a, 0 < theta < pi, eta(r, theta) < delta} (Theorem 1), with
eta(r, theta) = 1 - sin(theta) + phi(r) in the clockwise frame; a counter-clockwise scenario is
mirrored (theta -> 2 pi - theta) first.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twin.control import TWO_PI, eta, wrap_bearing


def clockwise_bearing(theta_rad: Any, direction: str) -> Any:
    """The bearing in the law's clockwise frame [rad]: theta (cw), (2 pi - theta) mod 2 pi (ccw)."""
    if direction == "cw":
        return theta_rad
    return wrap_bearing(TWO_PI - np.asarray(theta_rad))


def theta_region(circles: Any, delta: float, r_m: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
    """eta(r, theta) - delta on a (theta, r) grid (negative inside Theta, NaN below r_a) [-].

    Outside 0 < theta < pi, 1 - sin(theta) >= 1 > delta, so the sign alone marks Theta.

    r_m: ranges [m] (1-D); theta_rad: clockwise-frame bearings [rad] (1-D); result shape
    (len(theta_rad), len(r_m)), ready for a contour at level 0.
    """
    rr, tt = np.meshgrid(r_m, theta_rad)
    below = rr < circles.auxiliary_m
    values = eta(np.where(below, circles.auxiliary_m, rr), tt, circles) - delta
    return np.where(below, np.nan, values)
