"""The paper's BLF turn-rate law (eqs. control_new, control), in true-bearing and range-only form.

Notation (paper, Section III): range r [m], true bearing theta [rad] (heading measured anticlockwise
from the line of sight robot -> target), range rate rdot = -V cos(theta) [m/s], speed V [m/s],
circles r_d > r_a > r_s [m], k = 1/sqrt(r_d^2 - r_a^2) [1/m], phi and eta as in ``control.phi``.
Clockwise circulation (the paper's case) settles at theta = pi/2; counter-clockwise is its mirror
image (reflecting the plane maps theta -> -theta, Omega -> -Omega and leaves r, rdot unchanged).

    f       = V/r (1 - sin theta) - k V q(r)/r + kappa cos(theta) / (delta^2 - eta^2)  (eq. control)
    Omega   = f for r >= r_a, 0 inside the auxiliary circle                      (eq. control_new)

The range-only form uses sin(theta) = sqrt(V^2 - rdot^2)/V, cos(theta) = -rdot/V (valid for theta
in (0, pi), which the BLF law keeps invariant).

Measured inputs are not trusted:
- |rdot| > V (impossible for the kinematics, frequent with a differentiated, noisy range) is clipped
  to +-V and flagged ``range_rate_clipped``.
- The barrier denominator delta^2 - eta^2 is floored at ``barrier_floor * delta^2``. Where the floor
  acts (eta >= delta sqrt(1 - barrier_floor), which includes every true breach eta >= delta) the
  output is flagged ``barrier_breach``. The floored law keeps the sign of the barrier term and stays
  finite (|kappa cos(theta)/D| <= kappa / (barrier_floor delta^2)); since
  d(eta)/dt = -kappa cos^2(theta) / D <= 0 for any D > 0, it still never lets eta grow. On an ideal
  trajectory started in Theta the floor never acts if barrier_floor < 1 - eta(0)^2/delta^2
  (Theorem 1(c)); the certificate reports this.
- NaN or infinite r, rdot or theta raise ``NonFiniteInputError``.

Scalar Python floats take a ``math`` fast path (the physics loop calls these at 50-200 Hz); arrays
take a numpy path. Both evaluate the same expressions in the same order and give identical results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.control.circles import Circles
from twin.control.inputs import (
    ParameterError,
    finite_array,
    is_scalar,
    require_direction,
    require_finite,
    require_positive,
)
from twin.control.law_output import NP_FALSE, NP_TRUE, LawOutput
from twin.control.phi import Geometry, eta_from_parts, geometry, phi_array, phi_scalar

DEFAULT_BARRIER_FLOOR = 0.05
"""Default floor of (delta^2 - eta^2) as a fraction of delta^2: the barrier gain never exceeds
20 kappa / delta^2. The paper's scenario keeps delta^2 - eta^2 >= 0.21 delta^2, far from it."""


@dataclass(frozen=True)
class BLFParams:
    """Parameters of the BLF law.

    circles: the three radii [m]; the law needs r_d > r_a > 0 (Assumption 1 is the certificate's).
    speed_mps: forward speed V > 0 [m/s]. delta: barrier level, 0 < delta (< Delta to be certified).
    kappa: barrier gain > 0 [rad/s]. direction: "cw" (paper) or "ccw" (mirror image).
    barrier_floor: floor of (delta^2 - eta^2) as a fraction of delta^2, in (0, 1).
    """

    circles: Circles
    speed_mps: float
    delta: float
    kappa: float
    direction: str = "cw"
    barrier_floor: float = DEFAULT_BARRIER_FLOOR
    _geometry: Geometry = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        require_positive("speed_mps", self.speed_mps)
        require_positive("delta", self.delta)
        require_positive("kappa", self.kappa)
        require_direction(self.direction)
        floor = self.barrier_floor
        if not (isinstance(floor, (int, float)) and 0.0 < floor < 1.0):
            raise ParameterError("barrier_floor", floor, "must be a number in (0, 1)")
        object.__setattr__(self, "_geometry", geometry(self.circles))

    @property
    def k(self) -> float:
        """Gain k = 1/sqrt(r_d^2 - r_a^2) [1/m]."""
        return self._geometry.k

    @property
    def geometry(self) -> Geometry:
        """The constants of phi: k [1/m], r_d, r_a [m], q_d = q(r_d) [m], atan(beta) [rad]."""
        return self._geometry


def blf_core_scalar(r: float, s: float, c: float, p: BLFParams) -> tuple[float, float, bool]:
    """f(r, theta) of eq. control in the clockwise frame, for one range r >= r_a [m].

    s = sin(theta), c = cos(theta) [-] (the range-only form passes sqrt(V^2 - rdot^2)/V and
    -rdot/V). Returns (f [rad/s], eta [-], whether the barrier floor acted). No input checks and
    no switch at r_a: the callers (``blf_turn_rate``, ``blf_range_only_scalar``, the reference
    model's RK4 stages) do that. The compiled loop mirrors it float for float.
    """
    g, V, delta2 = p._geometry, p.speed_mps, p.delta * p.delta
    q = math.sqrt(max(r * r - g.r_a * g.r_a, 0.0))
    e = eta_from_parts(s, phi_scalar(r, q, g))
    gap = delta2 - e * e
    floor = p.barrier_floor * delta2
    breach = gap < floor
    if breach:
        gap = floor
    return V / r * (1.0 - s) - g.k * V * q / r + p.kappa * c / gap, e, breach


def _blf_core_array(r, s, c, p: BLFParams):
    g, V, delta2 = p._geometry, p.speed_mps, p.delta * p.delta
    q = np.sqrt(np.maximum(r * r - g.r_a * g.r_a, 0.0))
    e = eta_from_parts(s, phi_array(r, g))
    gap = delta2 - e * e
    floor = p.barrier_floor * delta2
    breach = gap < floor
    gap = np.where(breach, floor, gap)
    return V / r * (1.0 - s) - g.k * V * q / r + p.kappa * c / gap, e, breach


def blf_turn_rate(r: Any, theta: Any, params: BLFParams) -> LawOutput:
    """The BLF law from the true bearing: Omega = f(r, theta) for r >= r_a, else 0 [rad/s].

    r: range [m]; theta: true bearing [rad], any real value. CCW: Omega = -f(r, -theta).
    """
    sign = 1.0 if params.direction == "cw" else -1.0
    r_a = params._geometry.r_a
    if is_scalar(r) and is_scalar(theta):
        require_finite("r", r)
        require_finite("theta", theta)
        if r < r_a:
            return LawOutput(0.0, math.nan, NP_TRUE, NP_FALSE, NP_FALSE)
        omega, e, breach = blf_core_scalar(
            float(r), sign * math.sin(theta), math.cos(theta), params
        )
        return LawOutput(sign * omega, e, NP_FALSE, NP_TRUE if breach else NP_FALSE, NP_FALSE)
    r, theta = np.broadcast_arrays(finite_array("r", r), finite_array("theta", theta))
    return _blf_array(r, sign * np.sin(theta), np.cos(theta), sign, np.zeros(r.shape, bool), params)


def blf_turn_rate_range_only(r: Any, rdot: Any, params: BLFParams) -> LawOutput:
    """The BLF law from range and range rate, the form the lab runs [rad/s].

    r: range [m]; rdot: measured range rate [m/s], clipped to [-V, V].
    sin(theta) = sqrt(V^2 - rdot^2)/V, cos(theta) = -rdot/V. CCW: Omega = -f(r, rdot).
    """
    if is_scalar(r) and is_scalar(rdot):
        omega, e, inside, breach = blf_range_only_scalar(float(r), float(rdot), params)
        clipped = abs(rdot) > params.speed_mps
        return LawOutput(
            omega,
            e,
            NP_TRUE if inside else NP_FALSE,
            NP_TRUE if breach else NP_FALSE,
            NP_TRUE if clipped else NP_FALSE,
        )
    sign = 1.0 if params.direction == "cw" else -1.0
    V = params.speed_mps
    r, rdot = np.broadcast_arrays(finite_array("r", r), finite_array("rdot", rdot))
    clipped = np.abs(rdot) > V
    rd = np.clip(rdot, -V, V)
    return _blf_array(r, np.sqrt(V * V - rd * rd) / V, -rd / V, sign, clipped, params)


def blf_range_only_scalar(
    r: float, rdot: float, params: BLFParams
) -> tuple[float, float, bool, bool]:
    """``blf_turn_rate_range_only`` for one (r [m], rdot [m/s]) in plain Python numbers:
    (Omega [rad/s], eta, inside_aux, barrier_breach). The controller's per-tick path; the same
    floats as the array path. Raises ``NonFiniteInputError`` for a non-finite input."""
    if not (math.isfinite(r) and math.isfinite(rdot)):
        require_finite("r", r)
        require_finite("rdot", rdot)
    V = params.speed_mps
    rd = V if rdot > V else (-V if rdot < -V else rdot)
    if r < params._geometry.r_a:
        return 0.0, math.nan, True, False
    omega, e, breach = blf_core_scalar(r, math.sqrt(V * V - rd * rd) / V, -rd / V, params)
    return (omega if params.direction == "cw" else -omega), e, False, breach


def _blf_array(r, s, c, sign: float, clipped, params: BLFParams) -> LawOutput:
    inside = r < params._geometry.r_a
    safe_r = np.where(inside, params._geometry.r_a, r)
    omega, e, breach = _blf_core_array(safe_r, s, c, params)
    return LawOutput(
        np.where(inside, 0.0, sign * omega),
        np.where(inside, np.nan, e),
        inside,
        breach & ~inside,
        clipped,
    )
