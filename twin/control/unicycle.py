"""The exact unicycle under a sampled turn-rate law: the limit ``ideal = true`` is measured against.

State (x, y, psi): position [m] and heading [rad] in the world frame, forward speed V [m/s]:

    x' = V cos(psi),   y' = V sin(psi),   psi' = Omega.

The law is evaluated at the controller's ticks t_0 < t_1 < ... and its turn rate held between
them (zero-order hold), so each interval is an exact circular arc (a straight line for
Omega = 0). Over a step h with Omega held, with the half angle u = Omega h / 2,

    chord = V h sin(u) / u    (V h for u = 0; the series 1 - u^2/6 + u^4/120 below 1e-4)
    x += chord cos(psi + u),  y += chord sin(psi + u),  psi += Omega h,

which is the closed form x += (V / Omega)(sin(psi + Omega h) - sin psi), ... written so that it
does not cancel for small Omega. The closest approach to the target over an arc is found exactly
(``arc_min_range``), not from the samples.

What the law sees at a tick (``TickState``): the exact range r = |p - H| [m], the exact range
rate rdot = -V cos(theta) [m/s], and the true bearing theta = psi - gamma in [0, 2 pi) [rad],
gamma the line-of-sight angle from the robot to the target H. No MuJoCo, no I/O: the law is any
callable ``TickState -> Omega [rad/s]`` (``twin.scenario.ideal`` adapts a scenario's law to it
through the law interface).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from twin.control.bearing import bearing_rad
from twin.control.inputs import ParameterError

SERIES_BELOW = 1e-4
"""|u| = |Omega h / 2| below which sin(u)/u is its series (exact to double precision)."""


@dataclass(frozen=True)
class TickState:
    """What a law is given at a tick: time t_s [s], time since the previous tick period_s [s]
    (NaN at the first), range_m r [m], range_rate_mps rdot = -V cos theta [m/s] (exact),
    bearing_rad theta [rad, in [0, 2 pi)], and the pose x_m, y_m [m], heading_rad [rad]."""

    t_s: float
    period_s: float
    range_m: float
    range_rate_mps: float
    bearing_rad: float
    x_m: float
    y_m: float
    heading_rad: float


@dataclass(frozen=True)
class UnicycleRun:
    """An exact unicycle run sampled at the ticks (arrays read-only, one entry per tick).

    t_s [s]; x_m, y_m [m] (world frame); heading_rad [rad, wrapped to (-pi, pi]]; range_m [m];
    range_rate_mps [m/s]; bearing_rad [rad]; turn_rate_radps: Omega the law returned at the tick
    and held until the next [rad/s]. min_range_m: the exact minimum of r over [t_0, end_s] [m];
    min_range_t_s: when it is reached [s].
    """

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    range_m: np.ndarray
    range_rate_mps: np.ndarray
    bearing_rad: np.ndarray
    turn_rate_radps: np.ndarray
    min_range_m: float
    min_range_t_s: float


def _sinc(u: float) -> float:
    """sin(u) / u [-] (1 at u = 0)."""
    if abs(u) < SERIES_BELOW:
        u2 = u * u
        return 1.0 - u2 / 6.0 + u2 * u2 / 120.0
    return math.sin(u) / u


def arc_step(x: float, y: float, psi: float, speed_mps: float, omega_radps: float,
             h_s: float) -> tuple[float, float, float]:
    """(x, y, psi) after h_s [s] at speed V [m/s] and constant turn rate Omega [rad/s]: the
    exact arc (chord V h sinc(Omega h / 2) along psi + Omega h / 2). psi is not wrapped."""
    u = 0.5 * omega_radps * h_s
    chord = speed_mps * h_s * _sinc(u)
    mid = psi + u
    return x + chord * math.cos(mid), y + chord * math.sin(mid), psi + omega_radps * h_s


def _segment_min(x: float, y: float, psi: float, V: float, h: float,
                 hx: float, hy: float) -> tuple[float, float]:
    """Straight segment: (min distance to H [m], time into the step [s]) by projection."""
    c, s = math.cos(psi), math.sin(psi)
    along = (hx - x) * c + (hy - y) * s  # distance along the heading to the foot of H
    tau = min(max(along / V, 0.0), h)
    return math.hypot(x + V * tau * c - hx, y + V * tau * s - hy), tau


def arc_min_range(x: float, y: float, psi: float, speed_mps: float, omega_radps: float,
                  h_s: float, hx: float, hy: float) -> tuple[float, float]:
    """The exact minimum of |p(t) - H| over the arc of ``arc_step`` for t in [0, h_s], and the
    time into the step where it is reached [s].

    The arc lies on the circle of centre c = p + (V / Omega) n (n the left normal (-sin psi,
    cos psi)) and radius rho = V / |Omega|; on it the distance to H is least at the point towards
    H from c, reached when the heading has turned by the angle a from p to that point (taken in
    the direction of travel); it counts when a <= |Omega| h, else the ends are the candidates.
    """
    V, w, h = speed_mps, omega_radps, h_s
    if abs(0.5 * w * h) < SERIES_BELOW:
        return _segment_min(x, y, psi, V, h, hx, hy)
    end_x, end_y, _ = arc_step(x, y, psi, V, w, h)
    best = min((math.hypot(x - hx, y - hy), 0.0), (math.hypot(end_x - hx, end_y - hy), h))
    radius = V / w  # signed: > 0 turning left
    cx, cy = x - radius * math.sin(psi), y + radius * math.cos(psi)
    dist_c = math.hypot(hx - cx, hy - cy)
    if dist_c == 0.0:
        return best
    # Angle of p and of the point nearest H, seen from c; the heading turns with that angle.
    start = math.atan2(y - cy, x - cx)
    near = math.atan2(hy - cy, hx - cx)
    turned = (near - start) % (2.0 * math.pi) if w > 0 else (start - near) % (2.0 * math.pi)
    t_near = turned / abs(w)
    if t_near <= h:
        best = min(best, (abs(dist_c - abs(radius)), t_near))
    return best


def tick_state(t_s: float, period_s: float, x: float, y: float, psi: float, speed_mps: float,
               hx: float, hy: float) -> TickState:
    """The exact measurement at a pose: r = |p - H|, theta = psi - gamma wrapped to [0, 2 pi),
    rdot = -V cos(theta)."""
    theta = bearing_rad(psi, x, y, hx, hy)
    return TickState(t_s, period_s, math.hypot(x - hx, y - hy), -speed_mps * math.cos(theta),
                     theta, x, y, psi)


def integrate_unicycle(law: Callable[[TickState], float], pose: tuple[float, float, float],
                       speed_mps: float, ticks_s: Sequence[float], end_s: float,
                       target_xy: tuple[float, float] = (0.0, 0.0)) -> UnicycleRun:
    """The exact unicycle from ``pose`` = (x, y, psi) [m, m, rad] at ticks_s[0], the law called
    at every tick of ``ticks_s`` [s, increasing] and its Omega held to the next tick (the last to
    ``end_s`` [s]).

    Raises ``ParameterError`` for a non-positive speed, ticks that do not increase or end after
    ``end_s``, and a turn rate that is not a finite number (naming the tick).
    """
    if not speed_mps > 0:
        raise ParameterError("speed_mps", speed_mps, "must be > 0")
    times = [float(t) for t in ticks_s]
    if not times or any(b <= a for a, b in itertools.pairwise(times)):
        raise ParameterError("ticks_s", len(times), "must be non-empty and strictly increasing")
    if end_s < times[-1]:
        raise ParameterError("end_s", end_s, f"must not precede the last tick {times[-1]:g} s")
    hx, hy = target_xy
    x, y, psi = (float(v) for v in pose)
    rows, best = [], (math.inf, math.nan)
    for i, t in enumerate(times):
        period = t - times[i - 1] if i else math.nan
        state = tick_state(t, period, x, y, psi, speed_mps, hx, hy)
        omega = float(law(state))
        if not math.isfinite(omega):
            raise ParameterError("turn_rate_radps", omega, f"must be finite (tick at {t:g} s)")
        rows.append((t, x, y, math.atan2(math.sin(psi), math.cos(psi)), state.range_m,
                     state.range_rate_mps, state.bearing_rad, omega))
        h = (times[i + 1] if i + 1 < len(times) else end_s) - t
        if h > 0:
            d, tau = arc_min_range(x, y, psi, speed_mps, omega, h, hx, hy)
            if d < best[0]:
                best = (d, t + tau)
            x, y, psi = arc_step(x, y, psi, speed_mps, omega, h)
    if not times[-1] < end_s:
        best = min(best, (rows[-1][4], times[-1]))
    columns = [np.array(c, dtype=float) for c in zip(*rows, strict=True)]
    for c in columns:
        c.setflags(write=False)
    return UnicycleRun(*columns, min_range_m=best[0], min_range_t_s=best[1])
