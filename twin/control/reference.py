"""The ideal reference model: the paper's polar kinematics, RK4, exact auxiliary-circle crossings.

State (r, theta, gamma): range [m], true bearing [rad], line-of-sight angle robot -> target [rad].

    rdot     = -V cos(theta)                          (eq. robot_model_polar)
    thetadot = Omega(r, theta) + V sin(theta) / r
    gammadot = -V sin(theta) / r                      (from psi = theta + gamma, psidot = Omega)

Outside the auxiliary circle the state is advanced by classical 4th-order Runge-Kutta on a fixed
grid of step dt. When a step ends inside C_a, the crossing r = r_a is located within the step by
root finding on the RK4 map h -> r(h) (regula falsi, Illinois variant), and the motion inside C_a
is the exact straight line (Omega = 0): from (r0, theta0) after a path length s,

    r(s)     = sqrt(r0^2 - 2 s r0 cos(theta0) + s^2),
    theta(s) = atan2(r0 sin(theta0), r0 cos(theta0) - s),

leaving C_a after s_x = r0 cos(theta0) + sqrt(r_a^2 - r0^2 sin^2(theta0)) (= 2 r_a cos(theta_a) for
an entry at bearing theta_a) with theta = pi - theta_a; the closest approach is r0 |sin(theta0)|.
This is the "theory" the physics twin is compared against.

Accuracy: the laws' term q(r)/r = cos(asin(r_a/r)) has an infinite slope at r = r_a, so the vector
field is not Lipschitz on the circle and RK4 loses order on steps next to it; such steps (those that
come within V dt of r_a, and the crossing search) are split into FINE_SUBSTEPS RK4 substeps.
Measured on the paper's runs against dt = 0.1 ms over 30 s: dt = 1 ms (the default) is within
1.2e-8 m in r and 6e-9 s in entry times; dt = 10 ms within 7e-7 m and 1.2e-6 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.control.bearing import wrap_bearing
from twin.control.blf import BLFParams, blf_core_scalar
from twin.control.circles import Circles
from twin.control.inputs import ParameterError, require_direction, require_positive
from twin.control.phi import geometry
from twin.control.reference_crossing import StraightLine, crossing_step

LAWS = ("blf", "cao")
FINE_SUBSTEPS = 8
"""RK4 substeps for a step that comes within V dt of r = r_a, where the field is not smooth."""


@dataclass(frozen=True)
class ReferenceTrajectory:
    """A sampled ideal trajectory (arrays read-only, one sample per grid time).

    t_s [s], r_m [m], theta_rad (true bearing, wrapped to [0, 2 pi)) [rad], turn_rate_radps
    (Omega at the sample) [rad/s], inside_aux (r < r_a), eta (NaN inside C_a and for Cao) [-],
    x_m, y_m (robot position relative to the target) [m].
    aux_entries: crossings of r = r_a inwards (a start inside C_a is not one; see starts_inside).
    entry_times_s, entry_bearings_rad: one per entry [s], [rad in [0, 2 pi)]; exit_times_s: one per
    exit [s] (including leaving a start inside C_a).
    min_range_m: exact minimum of r over the run (closest approaches inside C_a included) [m].
    barrier_breach: the barrier floor acted at some sample (never for an ideal start in Theta).
    """

    law: str
    direction: str
    t_s: np.ndarray
    r_m: np.ndarray
    theta_rad: np.ndarray
    turn_rate_radps: np.ndarray
    inside_aux: np.ndarray
    eta: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    aux_entries: int
    entry_times_s: np.ndarray
    exit_times_s: np.ndarray
    entry_bearings_rad: np.ndarray
    min_range_m: float
    starts_inside: bool
    barrier_breach: bool


class _Law:
    """Omega(r, theta) outside C_a (no switch; defined slightly below r_a for RK4 stages)."""

    def __init__(self, law: str, circles: Circles, V: float, delta, kappa, direction: str):
        self.sign = 1.0 if direction == "cw" else -1.0
        if law == "blf":
            if delta is None or kappa is None:
                raise ParameterError("delta/kappa", (delta, kappa), "the BLF law needs both")
            self.params = BLFParams(circles, V, delta, kappa, direction)
        else:
            self.params = None
        self.g, self.V = geometry(circles), V

    def __call__(self, r: float, theta: float) -> tuple[float, float, bool]:
        """(Omega [rad/s], eta [-], barrier floor acted)."""
        sign = self.sign
        if self.params is not None:
            omega, e, breach = blf_core_scalar(
                r, sign * math.sin(theta), math.cos(theta), self.params
            )
            return sign * omega, e, breach
        g, V = self.g, self.V
        q = math.sqrt(max(r * r - g.r_a * g.r_a, 0.0))
        return sign * g.k * (-V * q / r + V * math.cos(theta)), math.nan, False


def _rk4(r: float, th: float, ga: float, h: float, law: _Law) -> tuple[float, float, float]:
    """One classical RK4 step of (r, theta, gamma) of length h [s]."""
    V = law.V

    def f(r_, th_):
        s, c = math.sin(th_), math.cos(th_)
        return -V * c, law(r_, th_)[0] + V * s / r_, -V * s / r_

    a = f(r, th)
    b = f(r + 0.5 * h * a[0], th + 0.5 * h * a[1])
    c = f(r + 0.5 * h * b[0], th + 0.5 * h * b[1])
    d = f(r + h * c[0], th + h * c[1])
    w = h / 6.0
    return (
        r + w * (a[0] + 2 * b[0] + 2 * c[0] + d[0]),
        th + w * (a[1] + 2 * b[1] + 2 * c[1] + d[1]),
        ga + w * (a[2] + 2 * b[2] + 2 * c[2] + d[2]),
    )


def _advance(r: float, th: float, ga: float, h: float, law: _Law, fine: bool):
    """RK4 over h [s]; ``fine`` splits it into FINE_SUBSTEPS steps (used next to r = r_a)."""
    if not fine:
        return _rk4(r, th, ga, h, law)
    sub = h / FINE_SUBSTEPS
    for _ in range(FINE_SUBSTEPS):
        r, th, ga = _rk4(r, th, ga, sub, law)
    return r, th, ga


def _time_grid(duration_s: float, dt_s: float) -> np.ndarray:
    n = math.floor(duration_s / dt_s + 1e-9)
    grid = np.arange(n + 1) * dt_s
    if duration_s - grid[-1] > 1e-9 * max(1.0, duration_s):
        grid = np.append(grid, duration_s)
    return grid


def simulate_reference(
    law: str,
    circles: Circles,
    speed_mps: float,
    r0_m: float,
    theta0_rad: float,
    duration_s: float,
    *,
    delta: float | None = None,
    kappa: float | None = None,
    direction: str = "cw",
    dt_s: float = 1e-3,
    gamma0_rad: float = 0.0,
) -> ReferenceTrajectory:
    """Integrate the ideal closed loop from (r0, theta0) for duration_s [s].

    law: "blf" (needs delta, kappa) or "cao". speed_mps: V [m/s]. r0_m: initial range [m].
    theta0_rad: initial true bearing [rad]. direction: "cw" or "ccw". dt_s: RK4 step [s].
    gamma0_rad: initial line-of-sight angle robot -> target [rad] (only for x_m, y_m).
    """
    if law not in LAWS:
        raise ParameterError("law", law, f"must be one of {', '.join(LAWS)}")
    require_direction(direction)
    for name, value in (("speed_mps", speed_mps), ("r0_m", r0_m), ("duration_s", duration_s),
                        ("dt_s", dt_s)):
        require_positive(name, value)
    for name, value in (("theta0_rad", theta0_rad), ("gamma0_rad", gamma0_rad)):
        if not math.isfinite(value):
            raise ParameterError(name, value, "must be finite")
    V = float(speed_mps)
    fn = _Law(law, circles, V, delta, kappa, direction)
    return _integrate(fn, law, direction, float(r0_m), float(theta0_rad), float(gamma0_rad),
                      _time_grid(float(duration_s), float(dt_s)))


def _integrate(fn: _Law, law: str, direction: str, r: float, th: float, ga: float,
               grid: np.ndarray) -> ReferenceTrajectory:
    r_a, V = fn.g.r_a, fn.V
    n = grid.size
    out = np.empty((6, n))
    inside_flags = np.zeros(n, dtype=bool)
    entries: list[float] = []
    exits: list[float] = []
    bearings: list[float] = []
    starts_inside = r < r_a
    line = StraightLine.start(0.0, r, th, ga, r_a, V) if starts_inside else None
    min_range, breach_any = r, False
    for i in range(n):
        t_end = float(grid[i])
        t = float(grid[i - 1]) if i else 0.0
        while i:
            if line is not None:
                if line.t_exit <= t_end:
                    min_range = min(min_range, line.min_range(t_end))
                    r, th, ga = line.at(line.t_exit)
                    r, t, line = r_a, line.t_exit, None
                    exits.append(t)
                    continue
                r, th, ga = line.at(t_end)
                break
            h = t_end - t
            if h <= 0.0:
                break
            r1, th1, ga1 = _rk4(r, th, ga, h, fn)
            if min(r, r1) < r_a + V * h:  # the step passes next to C_a: refine it
                r1, th1, ga1 = _advance(r, th, ga, h, fn, fine=True)
            if r1 >= r_a:
                r, th, ga = r1, th1, ga1
                break
            start = (r, th, ga)
            hc = crossing_step(lambda x, s=start: _advance(*s, x, fn, True)[0] - r_a, h)
            _, th_c, ga_c = _advance(*start, hc, fn, True) if hc > 0.0 else start
            if math.cos(th_c) <= 0.0:  # grazing the circle while moving outwards: no entry
                r, th, ga = max(r1, r_a), th1, ga1
                break
            r, th, ga, t = r_a, th_c, ga_c, t + hc
            line = StraightLine.start(t, r_a, th, ga, r_a, V)
            entries.append(t)
            bearings.append(wrap_bearing(th))
        inside = line is not None
        if inside:
            omega, e, breach = 0.0, math.nan, False
        else:
            omega, e, breach = fn(r, th)
        breach_any = breach_any or breach
        min_range = min(min_range, r)
        inside_flags[i] = inside
        out[:, i] = (r, wrap_bearing(th), omega, e, -r * math.cos(ga), -r * math.sin(ga))
    if line is not None:
        min_range = min(min_range, line.min_range(float(grid[-1])))
    arrays = [grid.astype(float), *out, inside_flags]
    for a in arrays:
        a.setflags(write=False)
    t_s, (r_m, theta, omega_s, eta_s, x, y) = arrays[0], arrays[1:7]
    return ReferenceTrajectory(
        law=law, direction=direction, t_s=t_s, r_m=r_m, theta_rad=theta, turn_rate_radps=omega_s,
        inside_aux=inside_flags, eta=eta_s, x_m=x, y_m=y, aux_entries=len(entries),
        entry_times_s=_frozen(entries), exit_times_s=_frozen(exits),
        entry_bearings_rad=_frozen(bearings), min_range_m=float(min_range),
        starts_inside=bool(starts_inside), barrier_breach=bool(breach_any),
    )


def _frozen(values: list[float]) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    a.setflags(write=False)
    return a
