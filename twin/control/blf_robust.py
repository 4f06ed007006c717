"""The BLF law with a chord guard: keeps r_s when (r, rdot) carry a bounded estimation error.

The paper's law (``control.blf``) keeps r_s through Theorem 2: it enters the auxiliary circle C_a
(r < r_a), where Omega = 0, at a bearing with sin(theta_a) = 1 + phi(r_a) - eta >= r_s / r_a, so
the straight chord it then drives passes the target at r_a sin(theta_a) >= r_s. That rests on
eta(t) < delta, i.e. on the law judging eta right. A filtered range sensor (lagged, correlated
(r, rdot) error) makes it misjudge eta; the robot then enters C_a at too shallow a bearing and the
straight chord breaches r_s (issue 26). This variant keeps the paper's law outside C_a and
replaces "Omega = 0 inside C_a" by a guard that turns away while the chord might be too close.

Notation as ``control.blf`` (clockwise frame; counter-clockwise is the mirror image,
Omega -> -Omega), with the estimate (r_hat [m], rdot_hat [m/s], clipped to [-V, V]) and four
parameters: eps_r [m] and eps_v [m/s], the assumed bounds of |r_hat - r| and |rdot_hat - rdot|
(noise and lag together); Omega_g > 0 [rad/s], the guard's turn rate (rho = V / Omega_g);
m_g >= 0 [m], its margin (level L = r_s + m_g). From the estimate, with c_hat = -rdot_hat / V:

    p       = r sin(theta)                        distance at which the heading line passes [m]
    s_lo    = sqrt(V^2 - min(V, |rdot_hat| + eps_v)^2) / V     <= sin(theta)
    c_hi    = min(1, (eps_v - rdot_hat) / V)                   >= cos(theta)
    r_lo    = max(r_hat - eps_r, 0);   p_lo = r_lo s_lo        <= r, <= p
    R_g     = sqrt(r_lo^2 + 2 rho p_lo + rho^2) - rho          <= r on the turn-away circle
    theta*  = asin(min(1, L / R_g));   Delta_psi = max(0, theta* - acos(c_hi))

The guard is a three-state machine (``GuardState``), advanced once per tick at controller time t:

    armed    -> turning   if c_hat > 0, r_hat < r_a + eps_r, p_lo < L and Delta_psi > 0;
                          the turn lasts until t + Delta_psi / Omega_g
    turning  -> settling  when that time has come
    settling -> armed     once c_hat <= 0 (the estimate says receding), then armed's test

    Omega = Omega_g                    while turning       (turn away from the target)
          = 0                          while settling      (the heading line, p >= L)
          = 0                          armed, r_hat < r_a  (the paper's chord)
          = f(r_hat, rdot_hat)         armed, r_hat >= r_a (eq. control)

The turn is open loop: its length comes from the estimate at the trigger only, so the filter's lag
after the turn (which the turn itself causes: r'' up to V (Omega_g + V / r)) cannot stretch it.
With bearing_source = "true" the guard uses the measured bearing: s_lo = sin(theta),
c_hi = c_hat = cos(theta) (clockwise frame), and f its true-bearing form.

Why it keeps r_s (docs/robust-law.md has the argument): if at the trigger |r_hat - r| <= eps_r and
|rdot_hat - rdot| <= eps_v with theta in (0, pi), then (i) turning, the robot drives a circle of
radius rho about a centre at D = sqrt(r^2 + 2 rho p + rho^2) >= R_g + rho from the target, so
r >= D - rho >= sqrt(r_1^2 + rho^2) - rho, r_1 the true range when the turn starts; (ii) the turn
raises theta by at least Delta_psi (the line of sight's rotation only adds), so afterwards
theta >= theta* and the straight line passes at p >= R_g sin(theta*) = L, or recedes; (iii) armed
and silent inside C_a, either p_lo >= L (p >= L), or Delta_psi = 0 (p >= L likewise), or the
estimate says receding while the robot approaches, so cos(theta) <= eps_v / V and
p >= r sqrt(1 - (eps_v / V)^2). Hence

    min r >= min(L, sqrt(r_1^2 + rho^2) - rho) sqrt(1 - (eps_v / V)^2).

With eps_r = eps_v = m_g = 0 the guard acts only on a chord that would breach r_s, which an ideal
run started in Theta never drives (Theorem 2): the law is then the paper's law.

Scalar Python floats only (the controller's per-tick path); NaN or infinite inputs raise
``NonFiniteInputError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from twin.control.blf import BLFParams, blf_core_scalar
from twin.control.inputs import ParameterError, require_finite

DEFAULT_RANGE_ERROR_M = 0.15
"""Default eps_r [m]: the guard acts below r_a + 0.15 m and charges 0.15 m off r_hat in p_lo; the
guaranteed range does not depend on it, the proof's premise does (docs/robust-law.md)."""
DEFAULT_RDOT_ERROR_MPS = 0.25
"""Default eps_v [m/s]: a round value under the 0.275 m/s up to which the paper's radii, V = 0.6 m/s
and the other defaults keep the bound min(L, R) sqrt(1 - (eps_v / V)^2) above r_s."""
DEFAULT_GUARD_TURN_RATE_RADPS = 3.0
"""Default Omega_g [rad/s]: rho = 0.2 m at V = 0.6 m/s; the wheels then need V + Omega_g d_w / 2 =
0.758 m/s of the Khepera IV's 0.8137 m/s."""
DEFAULT_GUARD_MARGIN_M = 0.05
"""Default m_g [m]: the guard acts while the chord's lower bound is under r_s + 5 cm."""


@dataclass(frozen=True)
class RobustBLFParams:
    """Parameters of the guarded BLF law.

    blf: the paper's law outside C_a (circles, V, delta, kappa, direction, barrier floor).
    range_error_m: eps_r >= 0 [m]; rdot_error_mps: eps_v in [0, V) [m/s] (assumed error bounds);
    guard_turn_rate_radps: Omega_g > 0 [rad/s]; guard_margin_m: m_g >= 0 [m].
    """

    blf: BLFParams
    range_error_m: float = DEFAULT_RANGE_ERROR_M
    rdot_error_mps: float = DEFAULT_RDOT_ERROR_MPS
    guard_turn_rate_radps: float = DEFAULT_GUARD_TURN_RATE_RADPS
    guard_margin_m: float = DEFAULT_GUARD_MARGIN_M

    def __post_init__(self) -> None:
        for name in ("range_error_m", "guard_margin_m"):
            _require_number(name, getattr(self, name), 0.0, math.inf, ">= 0 and finite")
        _require_number("rdot_error_mps", self.rdot_error_mps, 0.0, self.blf.speed_mps,
                        f"in [0, V) with V = {self.blf.speed_mps:g} m/s", open_high=True)
        _require_number("guard_turn_rate_radps", self.guard_turn_rate_radps, 0.0, math.inf,
                        "> 0 and finite", open_low=True)

    @property
    def guard_radius_m(self) -> float:
        """r_a + eps_r [m]: the guard acts only below this estimated range."""
        return self.blf.geometry.r_a + self.range_error_m

    @property
    def guard_level_m(self) -> float:
        """r_s + m_g [m]: the guard acts while p_lo is below it."""
        return self.blf.circles.safety_m + self.guard_margin_m


def _require_number(name: str, value: object, low: float, high: float, rule: str,
                    open_low: bool = False, open_high: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (value > low if open_low else value >= low) and (
            value < high if open_high else value <= high)
    if not ok:
        raise ParameterError(name, value, f"must be {rule}")


class GuardState(NamedTuple):
    """The guard's state between ticks: ``mode`` is "armed" (may start a turn), "turning" (turns
    at Omega_g until ``turn_end_s``) or "settling" (a turn is done; Omega = 0 until the estimate
    says receding, rdot_hat >= 0, then "armed"). turn_end_s [s] (controller time)."""

    mode: str = "armed"
    turn_end_s: float = -math.inf


ARMED = GuardState()


class RobustOutput(NamedTuple):
    """One tick of the guarded law: Omega [rad/s], eta [-] (NaN inside C_a), whether r_hat < r_a,
    whether the barrier floor acted, whether the guard turns, p_lo [m], and the next state."""

    turn_rate_radps: float
    eta: float
    inside_aux: bool
    barrier_breach: bool
    guard: bool
    chord_lo_m: float
    state: GuardState


def chord_lower_bound(r: float, s: float, eps_r: float) -> float:
    """p_lo = max(r - eps_r, 0) s [m]: a lower bound on p = r sin(theta) when |r_hat - r| <= eps_r
    and s <= sin(theta) (s from ``sin_lower_bound``, or the true sin(theta))."""
    return max(r - eps_r, 0.0) * s


def cos_upper_bound(rdot: float, speed_mps: float, eps_v: float) -> float:
    """min(1, (eps_v - rdot) / V): an upper bound on cos(theta) = -rdot / V when
    |rdot_hat - rdot| <= eps_v [-] (may be negative: then surely receding)."""
    return min(1.0, (eps_v - rdot) / speed_mps)


def sin_lower_bound(rdot: float, speed_mps: float, eps_v: float) -> float:
    """sqrt(V^2 - min(V, |rdot| + eps_v)^2) / V: a lower bound on sin(theta) for theta in (0, pi)
    when |rdot_hat - rdot| <= eps_v (rdot = -V cos(theta)) [-]."""
    a = min(speed_mps, abs(rdot) + eps_v)
    return math.sqrt(max(speed_mps * speed_mps - a * a, 0.0)) / speed_mps


def guard_range_bound(r_lo: float, p_lo: float, rho: float) -> float:
    """sqrt(r_lo^2 + 2 rho p_lo + rho^2) - rho [m]: a lower bound on r while the robot turns away
    on a circle of radius rho [m] from range r >= r_lo with chord p >= p_lo (the circle's centre
    lies at D = sqrt(r^2 + 2 rho p + rho^2) from the target, and r >= D - rho on it)."""
    return math.sqrt(r_lo * r_lo + 2.0 * rho * p_lo + rho * rho) - rho


def turn_budget_rad(cos_hi: float, level_m: float, range_lo_m: float) -> float:
    """Delta_psi = theta* - theta_lo [rad] (>= 0): theta_lo = acos(cos_hi), the least bearing
    the estimate allows, and theta* = asin(min(1, level / range_lo)), the bearing at which a
    chord from range >= range_lo passes at >= level [m]. Turning Delta_psi brings theta to
    >= theta* (the line of sight's own rotation only adds while theta is in (0, pi))."""
    theta_lo = math.acos(max(-1.0, min(1.0, cos_hi)))
    ratio = 1.0 if range_lo_m <= level_m else level_m / range_lo_m
    return max(0.0, math.asin(ratio) - theta_lo)


def robust_range_only_scalar(r: float, rdot: float, t_s: float, state: GuardState,
                             p: RobustBLFParams) -> RobustOutput:
    """The guarded law from (r_hat [m], rdot_hat [m/s]) at controller time t_s [s] in guard state
    ``state`` (module docstring); rdot_hat is clipped to [-V, V] as in the paper's form."""
    if not (math.isfinite(r) and math.isfinite(rdot)):
        require_finite("r", r)
        require_finite("rdot", rdot)
    V, eps_v = p.blf.speed_mps, p.rdot_error_mps
    rd = V if rdot > V else (-V if rdot < -V else rdot)
    bounds = (sin_lower_bound(rd, V, eps_v), cos_upper_bound(rd, V, eps_v))
    return _guarded(r, math.sqrt(V * V - rd * rd) / V, -rd / V, bounds, t_s, state, p)


def robust_true_bearing_scalar(r: float, theta: float, t_s: float, state: GuardState,
                               p: RobustBLFParams) -> RobustOutput:
    """The guarded law from r_hat [m] and the measured bearing theta [rad] (any real value)."""
    require_finite("r", r)
    require_finite("theta", theta)
    sign = 1.0 if p.blf.direction == "cw" else -1.0
    s, c = sign * math.sin(theta), math.cos(theta)
    return _guarded(r, s, c, (max(s, 0.0), c), t_s, state, p)


def _guarded(r: float, s: float, c: float, bounds: tuple[float, float], t_s: float,
             state: GuardState, p: RobustBLFParams) -> RobustOutput:
    """Omega from sin(theta) = s, cos(theta) = c (clockwise frame) and the bounds
    (s_lo <= sin(theta), c_hi >= cos(theta)); the sign of the output follows the direction."""
    s_lo, c_hi = bounds
    sign = 1.0 if p.blf.direction == "cw" else -1.0
    inside = r < p.blf.geometry.r_a
    chord = chord_lower_bound(r, s_lo, p.range_error_m)
    state = _next_state(state, r, c, c_hi, chord, t_s, p)
    if inside:
        eta, breach, omega = math.nan, False, 0.0
    else:
        omega, eta, breach = blf_core_scalar(r, s, c, p.blf)
    if state.mode == "settling":
        omega = 0.0
    guard = state.mode == "turning"
    if guard:
        omega = p.guard_turn_rate_radps
    return RobustOutput(sign * omega, eta, inside, breach, guard, chord, state)


def _next_state(state: GuardState, r: float, c: float, c_hi: float, chord: float, t_s: float,
                p: RobustBLFParams) -> GuardState:
    """The guard's transitions at this tick (the guard turns while the result is "turning")."""
    if state.mode == "turning":
        if t_s < state.turn_end_s:
            return state
        state = GuardState("settling", state.turn_end_s)
    if state.mode == "settling":
        if c > 0.0:
            return state
        state = ARMED
    if c > 0.0 and r < p.guard_radius_m and chord < p.guard_level_m:
        rho = p.blf.speed_mps / p.guard_turn_rate_radps
        r_lo = guard_range_bound(max(r - p.range_error_m, 0.0), chord, rho)
        budget = turn_budget_rad(c_hi, p.guard_level_m, r_lo)
        if budget > 0.0:
            return GuardState("turning", t_s + budget / p.guard_turn_rate_radps)
    return state
