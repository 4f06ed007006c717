"""The design certificate: every number the paper checks before a run, and whether they all hold.

With q_d = sqrt(r_d^2 - r_a^2), k = 1/q_d and beta = q_d / r_a (notation of the paper):

    Delta       = atan(beta)/beta + ln(r_d/r_a) - r_s/r_a      (Lemma 3: 0 < Delta < 1)
    delta      <= Delta                                         (Theorem 2: entry bearing safe)
    Theta       : r0 >= r_a, theta0 in (0, pi), eta0 < delta    (Theorem 1)
    W0          = 1/2 ln(delta^2 / (delta^2 - eta0^2))
    kappa_thr   = k V delta^2 e^(-2 W0) = k V (delta^2 - eta0^2)  (Theorem 6: kappa >= kappa_thr
                                                                    "-> at most one entry into C_a")
    kappa_proof = k V delta^2                                   (what Lemma 4's argument needs)
    |Omega|    <= V (k + 1/r_a) + kappa e^(2 W0) / delta^2     (Theorem 1(d))
    wheels      : V +- |Omega| d_w / 2 <= hardware limit
    A           = [[0, V], [-k^2 V, -kappa/delta^2]]            (Theorem 5, linearisation at
                                                                    (r_d, pi/2); eigenvalues of A)

Eigenvalues: the characteristic polynomial of A is l^2 + (kappa/delta^2) l + k^2 V^2, so
l = (-kappa +- sqrt(kappa^2 - 4 k^2 V^2 delta^4)) / (2 delta^2). The paper prints delta^2 instead of
delta^4 under the root; the real parts agree, the imaginary parts do not. ``eigenvalues`` are those
of A; ``eigenvalues_paper_formula`` reproduces the printed formula.

Theorem 6 as printed does not hold in general. Lemma 4 (Step 1) needs kappa/(delta^2 - eta^2) >= k V
at every later time, and bounds delta^2 - eta^2 from the wrong side: Theorem 1(c) gives
delta^2 - eta^2 >= delta^2 e^(-2 W0), but as eta decreases delta^2 - eta^2 grows towards delta^2, so
kappa >= kappa_thr only ensures it while eta = eta0. With the upper bound delta^2 - eta^2 <= delta^2
the same argument goes through for kappa >= kappa_proof = k V delta^2 (then d(theta - theta*)/dt >=
V (r - r_a)/r^2 >= 0 at the tangent bearing theta* = asin(r_a/r), the term the proof also omits).
Counterexample with the paper's radii, V = 0.6, delta = 0.5: start r0 = 1.6 m, theta0 = 2.3 rad
(in Theta, certified), kappa = 1.001 kappa_thr = 0.01426: two entries (tests/test_reference.py).
The certificate therefore reports both: ``theorem6_single_entry`` (kappa >= kappa_thr, the paper's
claim) and ``single_entry_proven`` (kappa >= kappa_proof). Neither is a condition of ``certified``.

Also derived: guaranteed_min_range_m = r_a (1 + phi(r_a) - eta0), a lower bound on r over the whole
run (each entry bearing has sin(theta_a) = 1 + phi(r_a) - eta(t_e) >= 1 + phi(r_a) - eta0, and the
closest approach inside C_a is r_a sin(theta_a)); it exceeds r_s whenever eta0 < delta <= Delta.

For the baseline law of Cao et al. the same geometry is reported, with |Omega| <= 2 k V and the
eigenvalues of its linearisation A = [[0, V], [-k^2 V, -k V]], but it is never certified.
Counter-clockwise circulation is certified in its mirror image: theta0 -> (-theta0) mod 2 pi.
"""

from __future__ import annotations

import math

import numpy as np

from twin.control.bearing import wrap_bearing
from twin.control.blf import DEFAULT_BARRIER_FLOOR
from twin.control.certificate_record import Certificate
from twin.control.circles import Circles
from twin.control.inputs import ParameterError, require_direction, require_positive
from twin.control.phi import eta_from_parts, geometry, phi

LAWS = ("blf", "cao")
NAN = math.nan

__all__ = ["LAWS", "Certificate", "certify"]


def _geometry_numbers(c: Circles) -> tuple[float, float, float, float]:
    """(k, beta, Delta, phi(r_a)), NaN when r_d > r_a > 0 fails."""
    r_d, r_a, r_s = c.desired_m, c.auxiliary_m, c.safety_m
    if not r_d > r_a > 0.0:
        return NAN, NAN, NAN, NAN
    g = geometry(c)
    beta = g.q_d / r_a
    return g.k, beta, math.atan(beta) / beta + math.log(r_d / r_a) - r_s / r_a, phi(r_a, c)


def _phi(r: float, c: Circles, k: float) -> float:
    """phi(r) (``control.phi``), NaN below r_a or for circles without a gain k."""
    return phi(r, c) if r >= c.auxiliary_m and math.isfinite(k) else NAN


def _eigenvalues(a11: float, a12: float, a21: float, a22: float) -> tuple[complex, complex]:
    if not all(math.isfinite(x) for x in (a11, a12, a21, a22)):
        return complex(NAN, NAN), complex(NAN, NAN)
    values = np.linalg.eigvals(np.array([[a11, a12], [a21, a22]]))
    ordered = sorted((complex(v) for v in values), key=lambda z: (z.real, z.imag))
    return ordered[0], ordered[1]


def _paper_eigenvalues(kappa: float, k: float, delta: float, V: float) -> tuple[complex, complex]:
    disc = complex(kappa * kappa - 4.0 * k * k * delta * delta * V * V) ** 0.5
    lo, hi = (-kappa - disc) / (2 * delta * delta), (-kappa + disc) / (2 * delta * delta)
    return tuple(sorted((lo, hi), key=lambda z: (z.real, z.imag)))  # type: ignore[return-value]


def _validate(speed_mps, delta, kappa, r0_m, theta0_rad, direction, law, wheel_base_m,
              wheel_limit_mps, circles: Circles) -> None:
    if law not in LAWS:
        raise ParameterError("law", law, f"must be one of {', '.join(LAWS)}")
    require_direction(direction)
    for name, value in (("speed_mps", speed_mps), ("wheel_base_m", wheel_base_m),
                        ("wheel_limit_mps", wheel_limit_mps)):
        require_positive(name, value)
    for name, value in (("delta", delta), ("kappa", kappa)):
        if law == "blf" or value is not None:
            require_positive(name, value)
    for name, value in (("circles.desired_m", circles.desired_m),
                        ("circles.auxiliary_m", circles.auxiliary_m),
                        ("circles.safety_m", circles.safety_m)):
        require_positive(name, value)
    if not (math.isfinite(r0_m) and r0_m > 0.0):
        raise ParameterError("r0_m", r0_m, "must be finite and > 0")
    if not math.isfinite(theta0_rad):
        raise ParameterError("theta0_rad", theta0_rad, "must be finite")


def certify(
    circles: Circles,
    speed_mps: float,
    delta: float | None,
    kappa: float | None,
    r0_m: float,
    theta0_rad: float,
    direction: str = "cw",
    law: str = "blf",
    wheel_base_m: float = 0.1054,
    wheel_limit_mps: float = 0.8137,
    barrier_floor: float = DEFAULT_BARRIER_FLOOR,
) -> Certificate:
    """Evaluate the paper's design conditions for one scenario (see the module docstring).

    circles: radii [m]; speed_mps: V [m/s]; delta, kappa: BLF parameters (may be None for "cao");
    r0_m: initial range [m]; theta0_rad: initial true bearing [rad]; direction: "cw" | "ccw";
    law: "blf" | "cao"; wheel_base_m: d_w [m]; wheel_limit_mps: per-wheel limit [m/s];
    barrier_floor: the laws' floor of (delta^2 - eta^2)/delta^2 (reported, never a failure).
    Radii that break Assumption 1 are reported in ``reasons``; nonsense inputs (non-positive speed,
    delta or kappa, unknown law) raise ``ParameterError``.
    """
    _validate(speed_mps, delta, kappa, r0_m, theta0_rad, direction, law, wheel_base_m,
              wheel_limit_mps, circles)
    V, r_d, r_a = float(speed_mps), circles.desired_m, circles.auxiliary_m
    d = NAN if delta is None else float(delta)
    kap = NAN if kappa is None else float(kappa)
    theta_cw = wrap_bearing(theta0_rad if direction == "cw" else -theta0_rad)
    conditions = circles.assumption_1()
    k, beta, Delta, phi_ra = _geometry_numbers(circles)
    phi0 = _phi(r0_m, circles, k)
    eta0 = eta_from_parts(math.sin(theta_cw), phi0)
    gap0 = d * d - eta0 * eta0
    W0 = 0.5 * math.log(d * d / gap0) if gap0 > 0 else (math.inf if math.isfinite(gap0) else NAN)
    in_range, in_bearing = r0_m >= r_a, 0.0 < theta_cw < math.pi
    in_eta = bool(eta0 < d)
    kappa_threshold = k * V * gap0 if gap0 > 0 else NAN
    if law == "blf":
        omega_bound = V * (k + 1.0 / r_a) + kap / gap0 if gap0 > 0 else math.inf
        eig = _eigenvalues(0.0, V, -k * k * V, -kap / (d * d))
        eig_paper = _paper_eigenvalues(kap, k, d, V)
    else:
        omega_bound = 2.0 * k * V
        eig = _eigenvalues(0.0, V, -k * k * V, -k * V)
        eig_paper = eig
    wheel_bound = V + 0.5 * omega_bound * wheel_base_m
    values = dict(
        assumption_1_holds=all(c.holds for c in conditions),
        delta_within_Delta=bool(d <= Delta),
        in_theta_range=bool(in_range), in_theta_bearing=bool(in_bearing), in_theta_eta=in_eta,
        wheel_bound_fits=bool(wheel_bound <= wheel_limit_mps),
    )
    radii = f"r_d = {r_d:.6g} m, r_a = {r_a:.6g} m, r_s = {circles.safety_m:.6g} m"
    reasons = _reasons(law, conditions, values, radii=radii, d=d, Delta=Delta, r0=r0_m, r_a=r_a,
                       theta_cw=theta_cw, eta0=eta0, wheel=wheel_bound, limit=wheel_limit_mps,
                       omega=omega_bound, d_w=wheel_base_m)
    return Certificate(
        law=law, direction=direction, desired_m=r_d, auxiliary_m=r_a, safety_m=circles.safety_m,
        speed_mps=V, delta=d, kappa=kap, r0_m=float(r0_m), theta0_rad=float(theta0_rad),
        theta0_cw_rad=theta_cw, assumption_1=conditions, k=k, beta=beta, Delta=Delta,
        phi_ra=phi_ra, phi0=phi0, eta0=eta0, W0=W0,
        in_theta=in_range and in_bearing and in_eta,
        kappa_threshold=kappa_threshold,
        theorem6_single_entry=bool(law == "blf" and kap >= kappa_threshold),
        kappa_single_entry_proven=k * V * d * d,
        single_entry_proven=bool(law == "blf" and in_range and in_bearing and in_eta
                                 and kap >= k * V * d * d),
        guaranteed_min_range_m=r_a * (1.0 + phi_ra - eta0) if in_eta else NAN,
        omega_bound_radps=omega_bound,
        equilibrium_turn_rate_radps=(-V / r_d if direction == "cw" else V / r_d),
        wheel_base_m=float(wheel_base_m), wheel_limit_mps=float(wheel_limit_mps),
        max_wheel_speed_bound_mps=wheel_bound, eigenvalues=eig, eigenvalues_paper_formula=eig_paper,
        barrier_floor=float(barrier_floor),
        barrier_floor_inactive=bool(gap0 > barrier_floor * d * d),
        certified=not reasons, reasons=tuple(reasons), **values,
    )


def _reasons(law: str, conditions, ok: dict[str, bool], *, radii, d, Delta, r0, r_a, theta_cw,
             eta0, wheel, limit, omega, d_w) -> list[str]:
    """One sentence, with its numbers, per condition that fails."""
    out = [f"Assumption 1 ({c.name}) {c.text} fails: {radii}" for c in conditions if not c.holds]
    if law == "cao":
        out.append("law 'cao' (the baseline of Cao et al.) carries no safety guarantee")
    if law == "blf" and not ok["delta_within_Delta"]:
        out.append(f"delta = {d:.6g} > Delta = {Delta:.6g} (Theorem 2 needs delta <= Delta)")
    if not ok["in_theta_range"]:
        out.append(f"initial range r0 = {r0:.6g} m < r_a = {r_a:.6g} m: outside Theta")
    if not ok["in_theta_bearing"]:
        out.append(
            f"initial bearing {math.degrees(theta_cw):.6g} deg (clockwise frame) is not in "
            "(0, 180) deg: outside Theta"
        )
    if law == "blf" and not ok["in_theta_eta"] and math.isfinite(eta0):  # NaN: r0 < r_a
        out.append(f"eta(0) = {eta0:.6g} >= delta = {d:.6g}: outside Theta")
    if not ok["wheel_bound_fits"] and math.isfinite(wheel):  # infinite only outside Theta
        out.append(
            f"wheel speed bound {wheel:.6g} m/s > hardware limit {limit:.6g} m/s "
            f"(|Omega| <= {omega:.6g} rad/s, d_w = {d_w:.6g} m)"
        )
    return out
