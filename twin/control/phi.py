"""The paper's phi(r), eta(r, theta) and W(eta): the one place phi is written.

With q(r) = sqrt(r^2 - r_a^2) and k = 1/q(r_d) (eq. gain_k):

    phi(r) = k [q(r) - q(r_d)] - k r_a [atan(q(r)/r_a) - atan(q(r_d)/r_a)] + ln(r_d / r)
           = integral_{r_d}^{r} [k sqrt(1 - r_a^2/s^2) - 1/s] ds           (closed form of eq. phi)
    eta    = 1 - sin(theta) + phi(r)                                                  (eq. eta)
    W(eta) = 1/2 ln(delta^2 / (delta^2 - eta^2))                                        (eq. W)

``phi_from_parts`` and ``eta_from_parts`` are the formulas; every caller (the laws' scalar and
array paths, the certificate, the trace's ``eta_true``) goes through them, so they all give the
same floats. The compiled loop (C) evaluates the same expressions in the same order.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from twin.control.circles import Circles
from twin.control.inputs import ParameterError, finite_array, is_scalar, require_finite


class Geometry(NamedTuple):
    """Constants of phi for one set of circles: k [1/m], r_d, r_a [m], q(r_d) [m], atan(beta)."""

    k: float
    r_d: float
    r_a: float
    q_d: float
    atan_beta: float


@lru_cache(maxsize=64)
def geometry(circles: Circles) -> Geometry:
    """The constants of phi; ``ParameterError`` unless r_d > r_a > 0 (finite)."""
    r_d, r_a = float(circles.desired_m), float(circles.auxiliary_m)
    if not (math.isfinite(r_d) and math.isfinite(r_a) and r_d > r_a > 0.0):
        raise ParameterError(
            "circles", (r_d, r_a), "the laws need finite radii with r_d > r_a > 0"
        )
    q_d = math.sqrt(r_d * r_d - r_a * r_a)
    return Geometry(1.0 / q_d, r_d, r_a, q_d, float(np.arctan(q_d / r_a)))


def gain_k(circles: Circles) -> float:
    """k = 1 / sqrt(r_d^2 - r_a^2) [1/m] (eq. gain_k): makes (r_d, pi/2) an equilibrium."""
    return geometry(circles).k


def phi_from_parts(q: Any, atan_q: Any, log_rd_r: Any, g: Geometry) -> Any:
    """phi from q = q(r) [m], atan(q / r_a) [rad] and ln(r_d / r) [-] (floats or arrays)."""
    return g.k * (q - g.q_d) - g.k * g.r_a * (atan_q - g.atan_beta) + log_rd_r


def eta_from_parts(sin_theta: Any, phi_r: Any) -> Any:
    """eta = 1 - sin(theta) + phi(r) [-] (eq. eta) from sin(theta) [-] and phi(r) [-] (floats or
    arrays), evaluated as (1 - sin(theta)) + phi(r)."""
    return 1.0 - sin_theta + phi_r


def phi_scalar(r: float, q: float, g: Geometry) -> float:
    """phi(r) for one range r >= r_a [m] whose q(r) [m] is known (the laws' per-tick path)."""
    return phi_from_parts(q, float(np.arctan(q / g.r_a)), float(np.log(g.r_d / r)), g)


def phi_array(r: np.ndarray, g: Geometry) -> np.ndarray:
    """phi(r) for ranges r >= r_a [m] (element-wise)."""
    q = np.sqrt(np.maximum(r * r - g.r_a * g.r_a, 0.0))
    return phi_from_parts(q, np.arctan(q / g.r_a), np.log(g.r_d / r), g)


def phi(r: Any, circles: Circles) -> Any:
    """phi(r) = integral_{r_d}^{r} [k sqrt(1 - r_a^2/s^2) - 1/s] ds in closed form [-].

    r: range [m], defined for r >= r_a (NaN below). phi >= 0 with phi(r_d) = 0 (Lemma 1).
    """
    g = geometry(circles)
    if is_scalar(r):
        require_finite("r", r)
        if not r >= g.r_a:
            return math.nan
        r = float(r)
        return phi_scalar(r, math.sqrt(max(r * r - g.r_a * g.r_a, 0.0)), g)
    r = finite_array("r", r)
    safe = np.where(r >= g.r_a, r, g.r_a)
    return np.where(r >= g.r_a, phi_array(safe, g), np.nan)


def eta(r: Any, theta: Any, circles: Circles) -> Any:
    """eta(r, theta) = 1 - sin(theta) + phi(r) [-] (eq. eta); zero only at (r_d, pi/2).

    r: range [m] (>= r_a, NaN below); theta: bearing in the clockwise frame [rad].
    """
    if is_scalar(r) and is_scalar(theta):
        require_finite("theta", theta)
        return eta_from_parts(math.sin(theta), phi(r, circles))
    theta = finite_array("theta", theta)
    return eta_from_parts(np.sin(theta), phi(r, circles))


def barrier_W(eta_value: Any, delta: float) -> Any:  # noqa: N802 (the paper's W)
    """W = 1/2 ln(delta^2 / (delta^2 - eta^2)) [-] (eq. W); +inf where |eta| >= delta."""
    if is_scalar(eta_value):
        gap = delta * delta - eta_value * eta_value
        return 0.5 * math.log(delta * delta / gap) if gap > 0.0 else math.inf
    e = np.asarray(eta_value, dtype=float)
    gap = delta * delta - e * e
    safe = np.where(gap > 0.0, gap, 1.0)
    return np.where(gap > 0.0, 0.5 * np.log(delta * delta / safe), np.inf)
