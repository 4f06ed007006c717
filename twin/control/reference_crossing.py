"""The reference model's exact pieces near the auxiliary circle: the crossing r = r_a within an
RK4 step (Illinois regula falsi), and the straight line inside C_a (Omega = 0).

From (r0, theta0) after a path length s inside C_a:

    r(s)     = sqrt(r0^2 - 2 s r0 cos(theta0) + s^2),
    theta(s) = atan2(r0 sin(theta0), r0 cos(theta0) - s),

leaving C_a after s_x = r0 cos(theta0) + sqrt(r_a^2 - r0^2 sin^2(theta0)); the closest approach
is r0 |sin(theta0)|.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass


def crossing_step(g: Callable[[float], float], h_max: float) -> float:
    """Root of g on [0, h_max] [s] with g(0) >= 0 > g(h_max), by Illinois regula falsi.

    g: the signed distance to the circle after a step of length h [m] (``reference`` passes
    r(h) - r_a along its RK4 map). Returns 0 when g(0) <= 0; else the bracket end nearer the
    root once the bracket is below 1e-15 max(1, h_max) or |g| < 1e-15 (at most 100 steps).
    """
    lo, hi, g_lo, g_hi = 0.0, h_max, g(0.0), g(h_max)
    if g_lo <= 0.0:
        return 0.0
    side = 0
    for _ in range(100):
        mid = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
        if not lo < mid < hi:
            mid = 0.5 * (lo + hi)
        g_mid = g(mid)
        if g_mid >= 0.0:
            lo, g_lo = mid, g_mid
            if side == 1:
                g_hi *= 0.5
            side = 1
        else:
            hi, g_hi = mid, g_mid
            if side == -1:
                g_lo *= 0.5
            side = -1
        if hi - lo < 1e-15 * max(1.0, h_max) or abs(g_mid) < 1e-15:
            break
    return lo if g_lo < -g_hi else hi


@dataclass(frozen=True)
class StraightLine:
    """Straight motion inside C_a (Omega = 0) at speed V [m/s] from time t0 [s] at range r0 [m],
    bearing theta0 and line-of-sight angle gamma0 [rad]; it leaves C_a after a path s_exit [m]."""

    t0: float
    r0: float
    th0: float
    ga0: float
    s_exit: float
    V: float

    @classmethod
    def start(cls, t0: float, r0: float, th0: float, ga0: float, r_a: float,
              V: float) -> StraightLine:
        """The line from (t0, r0, th0, ga0) inside the circle of radius r_a [m]."""
        c, s = r0 * math.cos(th0), r0 * math.sin(th0)
        return cls(t0, r0, th0, ga0, c + math.sqrt(max(r_a * r_a - s * s, 0.0)), V)

    @property
    def t_exit(self) -> float:
        """When the line leaves C_a [s]."""
        return self.t0 + self.s_exit / self.V

    def at(self, t: float) -> tuple[float, float, float]:
        """(r, theta, gamma) at time t; theta continuous (no wrap), psi = theta + gamma constant."""
        s_len = self.V * (t - self.t0)
        c, s = self.r0 * math.cos(self.th0), self.r0 * math.sin(self.th0)
        r = math.sqrt(max(self.r0 * self.r0 - 2.0 * s_len * c + s_len * s_len, 0.0))
        th = self.th0 + (math.atan2(s, c - s_len) - math.atan2(s, c))
        return r, th, self.th0 + self.ga0 - th

    def min_range(self, t_end: float) -> float:
        """Exact minimum of r from t0 to min(t_end, t_exit) [m]."""
        s_end = min(self.s_exit, self.V * (t_end - self.t0))
        s_star = self.r0 * math.cos(self.th0)
        if 0.0 <= s_star <= s_end:
            return abs(self.r0 * math.sin(self.th0))
        return min(self.r0, self.at(self.t0 + s_end / self.V)[0])
