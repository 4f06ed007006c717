"""A circumnavigation law that uses the range only: no range-rate, no bearing.

The twin's range-rate estimate is ignored. The law differentiates the range itself through a
first-order washout (a "dirty derivative" with time constant tau [s]), so it is a dynamic output
feedback on r alone, with state (the filter) that ``reset()`` clears at the start of each run:

    z'       = (r - z) / tau,           rdot_hat = (r - z) / tau    (z(0) = r at the first call)
    Omega_cw = -V / r_d - a (r - r_d) - b rdot_hat,    clipped to +-omega_max
    Omega    = Omega_cw (cw), -Omega_cw (ccw: the mirror image keeps r)

Linearised at (r_d, theta = pi/2) with e = r - r_d, and rdot_hat -> rdot for small tau:
e'' = -V (a + V / r_d^2) e - V b e', so the circle is a stable equilibrium for a > -V/r_d^2,
b > 0 (natural frequency w = sqrt(V (a + V/r_d^2)), damping ratio b V / (2 w)). There is no
barrier: nothing keeps the robot out of the safety circle from a bad start (README.md).

params: a [1/(m s)], b [1/m], tau_s [s], omega_max_radps [rad/s]. Diagnostics: ``rdot_hat``
(the law's own range-rate [m/s]) and ``range_error`` (r - r_d [m]).
"""

from __future__ import annotations

import math
from typing import ClassVar


class RangeOnlyWashout:
    diagnostics = ("rdot_hat", "range_error")
    DEFAULTS: ClassVar[dict[str, float]] = {
        "a": 0.0, "b": 2.0, "tau_s": 0.1, "omega_max_radps": 3.0}

    def __init__(self, params, context):
        unknown = set(params) - set(self.DEFAULTS)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; known: "
                             f"{sorted(self.DEFAULTS)}")
        p = {**self.DEFAULTS, **params}
        for key, value in p.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{key} = {value!r} must be a number")
        if not p["tau_s"] > 0 or not p["omega_max_radps"] > 0 or not p["b"] > 0:
            raise ValueError("tau_s, b and omega_max_radps must be > 0")
        V, r_d = context.speed_mps, context.circles.desired_m
        if not p["a"] > -V / (r_d * r_d):
            raise ValueError(f"a = {p['a']!r} must exceed -V / r_d^2 = {-V / r_d**2:.4g}")
        self.a, self.b, self.tau = float(p["a"]), float(p["b"]), float(p["tau_s"])
        self.omega_max = float(p["omega_max_radps"])
        self.sign = 1.0 if context.direction == "cw" else -1.0
        self.reset()

    def reset(self):
        self.z = math.nan
        self.t_last = math.nan

    def __call__(self, m):
        r = m.range_m
        if math.isnan(self.z):
            self.z = r
        else:  # exact discretisation of the washout over the time since the last call
            self.z = r + (self.z - r) * math.exp(-(m.t_s - self.t_last) / self.tau)
        self.t_last = m.t_s
        rdot_hat = (r - self.z) / self.tau
        e = r - m.circles.desired_m
        omega = -m.speed_mps / m.circles.desired_m - self.a * e - self.b * rdot_hat
        omega = max(-self.omega_max, min(self.omega_max, omega))
        return self.sign * omega, {"rdot_hat": rdot_hat, "range_error": e}
