"""The paper's turn-rate laws: the BLF law (eqs. control_new, control) and Cao et al.'s baseline.

Notation (paper, Section III): range r [m], true bearing theta [rad] (heading measured anticlockwise
from the line of sight robot -> target), range rate rdot = -V cos(theta) [m/s], speed V [m/s],
circles r_d > r_a > r_s [m], k = 1/sqrt(r_d^2 - r_a^2) [1/m]. Clockwise circulation (the paper's
case) settles at theta = pi/2; counter-clockwise is its mirror image (reflecting the plane maps
theta -> -theta, Omega -> -Omega and leaves r, rdot unchanged), settling at theta = 3 pi/2.

    phi(r)  = k [q(r) - q(r_d)] - k r_a [atan(q(r)/r_a) - atan(q(r_d)/r_a)] + ln(r_d / r),
              q(r) = sqrt(r^2 - r_a^2)                                     (closed form of eq. phi)
    eta     = 1 - sin(theta) + phi(r)                                                  (eq. eta)
    W(eta)  = 1/2 ln(delta^2 / (delta^2 - eta^2))                                       (eq. W)
    f       = V/r (1 - sin theta) - k V q(r)/r + kappa cos(theta) / (delta^2 - eta^2)  (eq. control)
    Omega   = f for r >= r_a, 0 inside the auxiliary circle                      (eq. control_new)
    Cao     = k [-V q(r)/r - rdot] for r >= r_a, else 0                          (eq. control_old)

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
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from twin.control.circles import Circles
from twin.errors import NonFiniteInputError, ScenarioError

DIRECTIONS = ("cw", "ccw")
DEFAULT_BARRIER_FLOOR = 0.05
"""Default floor of (delta^2 - eta^2) as a fraction of delta^2: the barrier gain never exceeds
20 kappa / delta^2. The paper's scenario keeps delta^2 - eta^2 >= 0.21 delta^2, far from it."""

_NP_TRUE, _NP_FALSE = np.True_, np.False_


class ParameterError(ScenarioError, ValueError):
    """A law or certificate parameter is out of range; ``key`` names the field."""


class LawOutput(NamedTuple):
    """What a turn-rate law returns (scalars for scalar input, arrays for array input).

    turn_rate_radps: Omega [rad/s], positive anticlockwise.
    eta: eta(r, theta) in the law's clockwise frame [-]; NaN inside C_a and for the Cao law.
    inside_aux: r < r_a (the law output is 0 there).
    barrier_breach: the floor replaced delta^2 - eta^2 (always False for Cao and inside C_a).
    range_rate_clipped: |rdot| > V was clipped to +-V (always False for the true-bearing forms).
    """

    turn_rate_radps: Any
    eta: Any
    inside_aux: Any
    barrier_breach: Any
    range_rate_clipped: Any


class _Geometry(NamedTuple):
    """Constants of phi for one set of circles: k [1/m], r_d, r_a [m], q(r_d) [m], atan(beta)."""

    k: float
    r_d: float
    r_a: float
    q_d: float
    atan_beta: float


@lru_cache(maxsize=64)
def _geometry(circles: Circles) -> _Geometry:
    r_d, r_a = float(circles.desired_m), float(circles.auxiliary_m)
    if not (math.isfinite(r_d) and math.isfinite(r_a) and r_d > r_a > 0.0):
        raise ParameterError(
            "circles", (r_d, r_a), "the laws need finite radii with r_d > r_a > 0"
        )
    q_d = math.sqrt(r_d * r_d - r_a * r_a)
    return _Geometry(1.0 / q_d, r_d, r_a, q_d, float(np.arctan(q_d / r_a)))


def gain_k(circles: Circles) -> float:
    """k = 1 / sqrt(r_d^2 - r_a^2) [1/m] (eq. gain_k): makes (r_d, pi/2) an equilibrium."""
    return _geometry(circles).k


def _phi_scalar(r: float, g: _Geometry) -> float:
    q = math.sqrt(max(r * r - g.r_a * g.r_a, 0.0))
    return (
        g.k * (q - g.q_d)
        - g.k * g.r_a * (float(np.arctan(q / g.r_a)) - g.atan_beta)
        + float(np.log(g.r_d / r))
    )


def _phi_array(r: np.ndarray, g: _Geometry) -> np.ndarray:
    q = np.sqrt(np.maximum(r * r - g.r_a * g.r_a, 0.0))
    return (
        g.k * (q - g.q_d)
        - g.k * g.r_a * (np.arctan(q / g.r_a) - g.atan_beta)
        + np.log(g.r_d / r)
    )


def phi(r: Any, circles: Circles) -> Any:
    """phi(r) = integral_{r_d}^{r} [k sqrt(1 - r_a^2/s^2) - 1/s] ds in closed form [-].

    r: range [m], defined for r >= r_a (NaN below). phi >= 0 with phi(r_d) = 0 (Lemma 1).
    """
    g = _geometry(circles)
    if _is_scalar(r):
        _require_finite("r", r)
        return _phi_scalar(float(r), g) if r >= g.r_a else math.nan
    r = _finite_array("r", r)
    safe = np.where(r >= g.r_a, r, g.r_a)
    return np.where(r >= g.r_a, _phi_array(safe, g), np.nan)


def eta(r: Any, theta: Any, circles: Circles) -> Any:
    """eta(r, theta) = 1 - sin(theta) + phi(r) [-] (eq. eta); zero only at (r_d, pi/2).

    r: range [m] (>= r_a, NaN below); theta: bearing in the clockwise frame [rad].
    """
    if _is_scalar(r) and _is_scalar(theta):
        _require_finite("theta", theta)
        return 1.0 - math.sin(theta) + phi(r, circles)
    theta = _finite_array("theta", theta)
    return 1.0 - np.sin(theta) + phi(r, circles)


def barrier_W(eta_value: Any, delta: float) -> Any:  # noqa: N802 (the paper's W)
    """W = 1/2 ln(delta^2 / (delta^2 - eta^2)) [-] (eq. W); +inf where |eta| >= delta."""
    if _is_scalar(eta_value):
        gap = delta * delta - eta_value * eta_value
        return 0.5 * math.log(delta * delta / gap) if gap > 0.0 else math.inf
    e = np.asarray(eta_value, dtype=float)
    gap = delta * delta - e * e
    safe = np.where(gap > 0.0, gap, 1.0)
    return np.where(gap > 0.0, 0.5 * np.log(delta * delta / safe), np.inf)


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
    _geometry: _Geometry = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _require_positive("speed_mps", self.speed_mps)
        _require_positive("delta", self.delta)
        _require_positive("kappa", self.kappa)
        _require_direction(self.direction)
        floor = self.barrier_floor
        if not (isinstance(floor, (int, float)) and 0.0 < floor < 1.0):
            raise ParameterError("barrier_floor", floor, "must be a number in (0, 1)")
        object.__setattr__(self, "_geometry", _geometry(self.circles))

    @property
    def k(self) -> float:
        """Gain k = 1/sqrt(r_d^2 - r_a^2) [1/m]."""
        return self._geometry.k

    @property
    def geometry(self) -> _Geometry:
        """The constants of phi: k [1/m], r_d, r_a [m], q_d = q(r_d) [m], atan(beta) [rad]."""
        return self._geometry


# ----------------------------------------------------------------------------- BLF law


def _blf_core_scalar(r: float, s: float, c: float, p: BLFParams) -> tuple[float, float, bool]:
    """f(r, theta) of eq. control for r >= r_a (clockwise frame): (Omega, eta, floor acted)."""
    g, V, delta2 = p._geometry, p.speed_mps, p.delta * p.delta
    q = math.sqrt(max(r * r - g.r_a * g.r_a, 0.0))
    phi_r = (  # _phi_scalar(r, g), written out: this runs every control tick
        g.k * (q - g.q_d)
        - g.k * g.r_a * (float(np.arctan(q / g.r_a)) - g.atan_beta)
        + float(np.log(g.r_d / r))
    )
    e = 1.0 - s + phi_r
    gap = delta2 - e * e
    floor = p.barrier_floor * delta2
    breach = gap < floor
    if breach:
        gap = floor
    return V / r * (1.0 - s) - g.k * V * q / r + p.kappa * c / gap, e, breach


def _blf_core_array(r, s, c, p: BLFParams):
    g, V, delta2 = p._geometry, p.speed_mps, p.delta * p.delta
    q = np.sqrt(np.maximum(r * r - g.r_a * g.r_a, 0.0))
    e = 1.0 - s + _phi_array(r, g)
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
    if _is_scalar(r) and _is_scalar(theta):
        _require_finite("r", r)
        _require_finite("theta", theta)
        if r < r_a:
            return LawOutput(0.0, math.nan, _NP_TRUE, _NP_FALSE, _NP_FALSE)
        omega, e, breach = _blf_core_scalar(
            float(r), sign * math.sin(theta), math.cos(theta), params
        )
        return LawOutput(sign * omega, e, _NP_FALSE, _NP_TRUE if breach else _NP_FALSE, _NP_FALSE)
    r, theta = np.broadcast_arrays(_finite_array("r", r), _finite_array("theta", theta))
    return _blf_array(r, sign * np.sin(theta), np.cos(theta), sign, np.zeros(r.shape, bool), params)


def blf_turn_rate_range_only(r: Any, rdot: Any, params: BLFParams) -> LawOutput:
    """The BLF law from range and range rate, the form the lab runs [rad/s].

    r: range [m]; rdot: measured range rate [m/s], clipped to [-V, V].
    sin(theta) = sqrt(V^2 - rdot^2)/V, cos(theta) = -rdot/V. CCW: Omega = -f(r, rdot).
    """
    if _is_scalar(r) and _is_scalar(rdot):
        omega, e, inside, breach = blf_range_only_scalar(float(r), float(rdot), params)
        clipped = abs(rdot) > params.speed_mps
        return LawOutput(
            omega,
            e,
            _NP_TRUE if inside else _NP_FALSE,
            _NP_TRUE if breach else _NP_FALSE,
            _NP_TRUE if clipped else _NP_FALSE,
        )
    sign = 1.0 if params.direction == "cw" else -1.0
    V = params.speed_mps
    r, rdot = np.broadcast_arrays(_finite_array("r", r), _finite_array("rdot", rdot))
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
        _require_finite("r", r)
        _require_finite("rdot", rdot)
    V = params.speed_mps
    rd = V if rdot > V else (-V if rdot < -V else rdot)
    if r < params._geometry.r_a:
        return 0.0, math.nan, True, False
    omega, e, breach = _blf_core_scalar(r, math.sqrt(V * V - rd * rd) / V, -rd / V, params)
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


# ----------------------------------------------------------------------------- Cao et al.


def cao_turn_rate(
    r: Any, rdot: Any, circles: Circles, speed_mps: float, direction: str = "cw"
) -> LawOutput:
    """Cao et al.'s baseline (eq. control_old): Omega = k [-V q(r)/r - rdot] for r >= r_a [rad/s].

    r: range [m]; rdot: range rate [m/s], clipped to [-V, V]; CCW: Omega = -(same).
    No barrier, no safety guarantee; eta is NaN.
    """
    g = _geometry(circles)
    _require_positive("speed_mps", speed_mps)
    sign = 1.0 if _require_direction(direction) == "cw" else -1.0
    V = float(speed_mps)
    if _is_scalar(r) and _is_scalar(rdot):
        _require_finite("r", r)
        _require_finite("rdot", rdot)
        clipped = abs(rdot) > V
        rd = (V if rdot > 0 else -V) if clipped else float(rdot)
        flag = _NP_TRUE if clipped else _NP_FALSE
        if r < g.r_a:
            return LawOutput(0.0, math.nan, _NP_TRUE, _NP_FALSE, flag)
        q = math.sqrt(max(r * r - g.r_a * g.r_a, 0.0))
        omega = g.k * (-V * q / r - rd)
        return LawOutput(sign * omega, math.nan, _NP_FALSE, _NP_FALSE, flag)
    r, rdot = np.broadcast_arrays(_finite_array("r", r), _finite_array("rdot", rdot))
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
    if _is_scalar(theta):
        _require_finite("theta", theta)
        rdot = -float(speed_mps) * math.cos(theta)
    else:
        rdot = -float(speed_mps) * np.cos(_finite_array("theta", theta))
    return cao_turn_rate(r, rdot, circles, speed_mps, direction)  # |V cos| <= V: never clipped


# ----------------------------------------------------------------------------- input checks


def _is_scalar(x: Any) -> bool:
    return isinstance(x, (float, int))


def _require_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise NonFiniteInputError(name, value)


def _finite_array(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    finite = np.isfinite(arr)
    if not finite.all():
        raise NonFiniteInputError(name, arr[~finite].flat[0].item())
    return arr


def _require_positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, "must be a number")
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(name, value, "must be finite and > 0")


def _require_direction(direction: Any) -> str:
    if direction not in DIRECTIONS:
        raise ParameterError("direction", direction, f"must be one of {', '.join(DIRECTIONS)}")
    return direction
