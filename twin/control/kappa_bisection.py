"""The tight Theorem 6 constant: the least kappa that gives at most one entry into C_a.

For a start (r0, theta0) in Theta and the BLF law with (r_d, r_a, r_s, V, delta) fixed, let
N(kappa) be the number of entries into the auxiliary circle of the ideal reference model
(``reference.simulate_reference``: RK4, exact crossings of r = r_a, straight lines inside C_a).
``least_single_entry_kappa`` bisects over kappa for

    kappa*(r0, theta0) = inf { kappa > 0 : N(kappa) <= 1 },

on a logarithmic scale, between ``kappa_min`` and kappa_proof = k V delta^2 (where the corrected
Lemma 4 argument proves N <= 1). Bisection finds *a* switch from N >= 2 to N <= 1 and is exact
only if the set {N <= 1} is an interval [kappa*, inf); ``scan_entries`` evaluates N on a fine
grid of kappa to check that (``single_entry_is_upward_closed``). Stopping rule: the bracket
[kappa_low, kappa_high] (kappa_low gave N >= 2, kappa_high gave N <= 1) satisfies
kappa_high / kappa_low - 1 <= rel_tol.

When N is final: outside C_a eta never increases (Theorem 1(b)), and on r = r_a
eta = 1 - sin(theta) + phi(r_a) >= phi(r_a). So once eta < phi(r_a) outside C_a the robot can
never reach r_a again and the count is final; and a count of 2 already decides "more than one".
``count_entries`` integrates for ``duration_s``, doubling it until one of the two holds or
``max_duration_s`` is reached (then the count is reported as not final).

The paper's threshold is kappa_thr = k V delta^2 e^(-2 W(0)) = k V (delta^2 - eta0^2) (Theorem 6,
per start); ``certificate.certify`` computes both constants. Pure: no MuJoCo, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from twin.control.certificate import certify
from twin.control.circles import Circles
from twin.control.inputs import ParameterError, require_positive
from twin.control.phi import eta, phi
from twin.control.reference import simulate_reference

__all__ = ["EntryCount", "KappaBracket", "count_entries", "least_single_entry_kappa",
           "scan_entries", "single_entry_is_upward_closed", "theta_grid"]


@dataclass(frozen=True)
class EntryCount:
    """N(kappa) for one start: ``entries`` into C_a, ``final`` (the count cannot change later:
    eta fell below phi(r_a) outside C_a, or entries >= 2), the simulated ``duration_s`` [s],
    ``min_range_m`` [m] over it, and the entry bearings [rad] (for the record)."""

    kappa: float
    entries: int
    final: bool
    duration_s: float
    min_range_m: float
    entry_bearings_rad: tuple[float, ...]

    @property
    def single(self) -> bool:
        """At most one entry (only meaningful when ``final``)."""
        return self.entries <= 1


@dataclass(frozen=True)
class KappaBracket:
    """The bisection's result for one start (module docstring).

    r0_m [m], theta0_rad [rad] (clockwise frame), eta0 [-]; kappa_threshold: the paper's
    k V delta^2 e^(-2 W(0)); kappa_proof: k V delta^2. status: "bracketed" (kappa* in
    (kappa_low, kappa_high]), "below_min" (N <= 1 already at kappa_min: kappa* <= kappa_min,
    kappa_low NaN), "not_final" (a count in the search did not settle within max_duration_s),
    "proof_fails" (N >= 2 at kappa_proof, which would contradict the corrected Lemma 4).
    evaluations: every N(kappa) computed, in order.
    """

    r0_m: float
    theta0_rad: float
    eta0: float
    kappa_threshold: float
    kappa_proof: float
    kappa_low: float
    kappa_high: float
    status: str
    evaluations: tuple[EntryCount, ...]

    @property
    def kappa_tight(self) -> float:
        """The upper end of the bracket: the least kappa found to give N <= 1."""
        return self.kappa_high


def count_entries(
    circles: Circles, speed_mps: float, delta: float, kappa: float, r0_m: float,
    theta0_rad: float, *, dt_s: float = 1e-2, duration_s: float = 20.0,
    max_duration_s: float = 640.0,
) -> EntryCount:
    """N(kappa) from (r0 [m], theta0 [rad]) with the ideal model at RK4 step dt_s [s],
    integrating duration_s [s], doubled up to max_duration_s [s] until final (module docstring).
    """
    require_positive("kappa", kappa)
    phi_ra = phi(circles.auxiliary_m, circles)
    while True:
        tr = simulate_reference("blf", circles, speed_mps, r0_m, theta0_rad, duration_s,
                                delta=delta, kappa=kappa, dt_s=dt_s)
        settled = bool(np.any(tr.eta < phi_ra))  # NaN inside C_a compares False
        final = settled or tr.aux_entries >= 2
        if final or duration_s >= max_duration_s:
            return EntryCount(float(kappa), tr.aux_entries, final, float(duration_s),
                              tr.min_range_m, tuple(float(b) for b in tr.entry_bearings_rad))
        duration_s = min(2.0 * duration_s, max_duration_s)


def least_single_entry_kappa(
    circles: Circles, speed_mps: float, delta: float, r0_m: float, theta0_rad: float, *,
    kappa_min: float = 1e-3, rel_tol: float = 1e-3, dt_s: float = 1e-2,
    max_duration_s: float = 640.0,
) -> KappaBracket:
    """Bisect (geometric midpoints) for kappa* of one start in Theta (module docstring).

    circles: radii [m]; speed_mps: V [m/s]; delta: the barrier's delta [-]; r0_m [m];
    theta0_rad: clockwise-frame bearing [rad]; kappa_min: lower end of the search [rad/s];
    rel_tol: stop when kappa_high / kappa_low - 1 <= rel_tol; dt_s: RK4 step [s].
    """
    require_positive("rel_tol", rel_tol)
    require_positive("kappa_min", kappa_min)
    cert = certify(circles, speed_mps, delta, kappa_min, r0_m, theta0_rad)
    if not cert.in_theta:
        raise ParameterError("(r0_m, theta0_rad)", (r0_m, theta0_rad), "must lie in Theta")
    proof = cert.kappa_single_entry_proven
    if not kappa_min < proof:
        raise ParameterError("kappa_min", kappa_min, f"must be < k V delta^2 = {proof:.6g}")
    evals: list[EntryCount] = []

    def n(kappa: float) -> EntryCount:
        evals.append(count_entries(circles, speed_mps, delta, kappa, r0_m, theta0_rad,
                                   dt_s=dt_s, max_duration_s=max_duration_s))
        return evals[-1]

    def result(low: float, high: float, status: str) -> KappaBracket:
        return KappaBracket(float(r0_m), float(theta0_rad), cert.eta0, cert.kappa_threshold,
                            proof, low, high, status, tuple(evals))

    top = n(proof)
    if not top.final:
        return result(math.nan, proof, "not_final")
    if not top.single:
        return result(proof, math.nan, "proof_fails")
    bottom = n(kappa_min)
    if not bottom.final:
        return result(math.nan, proof, "not_final")
    if bottom.single:
        return result(math.nan, kappa_min, "below_min")
    low, high = kappa_min, proof
    while high / low - 1.0 > rel_tol:
        mid = math.sqrt(low * high)
        c = n(mid)
        if not c.final:
            return result(low, high, "not_final")
        low, high = (low, mid) if c.single else (mid, high)
    return result(low, high, "bracketed")


def scan_entries(
    circles: Circles, speed_mps: float, delta: float, r0_m: float, theta0_rad: float,
    kappas: Sequence[float], *, dt_s: float = 1e-2, max_duration_s: float = 640.0,
) -> tuple[EntryCount, ...]:
    """N(kappa) at every kappa of ``kappas`` [rad/s] (the monotonicity check's fine scan)."""
    return tuple(count_entries(circles, speed_mps, delta, k, r0_m, theta0_rad, dt_s=dt_s,
                               max_duration_s=max_duration_s) for k in kappas)


def single_entry_is_upward_closed(counts: Sequence[EntryCount]) -> bool:
    """Whether, in increasing kappa, N <= 1 never switches back to N >= 2 (the property the
    bisection needs), over final counts only."""
    ordered = sorted((c for c in counts if c.final), key=lambda c: c.kappa)
    seen_single = False
    for c in ordered:
        if c.single:
            seen_single = True
        elif seen_single:
            return False
    return True


def theta_grid(
    circles: Circles, delta: float, r_step_m: float, theta_step_rad: float,
) -> tuple[tuple[float, float], ...]:
    """Starts (r0 [m], theta0 [rad]) of a rectangular grid that lie in Theta.

    r0 = r_a, r_a + r_step_m, ... up to the last r beyond r_d with phi(r) < delta (Theta is
    bounded: eta >= phi(r), and phi grows without bound beyond r_d); theta0 = theta_step_rad,
    2 theta_step_rad, ... < pi; kept where eta(r0, theta0) < delta.
    """
    require_positive("r_step_m", r_step_m)
    require_positive("theta_step_rad", theta_step_rad)
    r_a, r_d = circles.auxiliary_m, circles.desired_m
    count = 1
    while r_a + count * r_step_m <= r_d or phi(r_a + count * r_step_m, circles) < delta:
        count += 1  # phi falls from r_a to r_d and grows beyond: stop past r_d at phi >= delta
    radii = r_a + r_step_m * np.arange(count)
    thetas = theta_step_rad * np.arange(1, math.ceil(math.pi / theta_step_rad))
    thetas = thetas[thetas < math.pi]
    return tuple((float(r), float(t)) for r in radii for t in thetas
                 if eta(float(r), float(t), circles) < delta)
