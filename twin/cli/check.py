"""``twin check``: the design certificate of a scenario's law, as text or one JSON object.

For "blf" and "cao" it is the paper's certificate; for "blf_robust" the guard's certificate
(``control.certificate_robust``: what is proven, what is assumed, what only a sweep measures)
around the paper's; for a user's law (``module:attribute``) it is
what the module's ``certify(scenario) -> dict`` returns (certified when its ``"certified"`` is
true), and a law whose module offers none has no certificate.
Exit status: 0 certified; 1 valid but not certified (reasons listed) or no certificate; 2 invalid
input.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
from collections.abc import Callable

from twin.cli import EXIT_FAILED, EXIT_OK
from twin.cli.common import add_scenario_arguments
from twin.cli.run import refuse_wrong_file
from twin.control.certificate import Certificate
from twin.control.certificate_robust import RobustCertificate
from twin.errors import LawError, ScenarioError
from twin.law.reference import resolve_law
from twin.scenario import Scenario, load_scenario
from twin.scenario.design import certificate_for, law_certificate, robust_certificate_for


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "check", help="print the design certificate (Assumption 1, Delta, Theta, kappa, wheels)",
        description=__doc__.splitlines()[0],
    )
    add_scenario_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def _wheel_bound(cert: Certificate) -> str:
    """``wheels <= 0.8 m/s``, or why there is no bound (Theorem 1(d) bounds Omega through
    W(0), which is infinite for a start outside Theta)."""
    bound = cert.max_wheel_speed_bound_mps
    if math.isfinite(bound):
        return f"wheels <= {bound:.4f} m/s"
    return "wheels: no bound (Theorem 1(d) needs a start in Theta, eta(0) < delta)"


FLEET_NOT_COVERED = ("the paper's analysis (and blf_robust's) is of one robot: robots that "
                     "touch each other push each other, which no certificate here covers; "
                     "`twin run` measures the fleet")


def run(args: argparse.Namespace) -> int:
    refuse_wrong_file(args.scenario, "scenario")
    scenario = load_scenario(args.scenario, args.overrides)
    if scenario.fleet is not None:
        return _fleet(scenario, args)
    return _single(scenario, args)


def _fleet(scenario: Scenario, args: argparse.Namespace) -> int:
    """Each robot's own certificate (about the target, as if alone), then the fleet's verdict:
    never certified (exit 1), with the reason."""
    outputs = {}
    for member in scenario.fleet.members:
        text = io.StringIO()
        with contextlib.redirect_stdout(text):
            _single(member.scenario, args)
        outputs[member.name] = text.getvalue()
    if args.json:
        out = {"scenario": scenario.name, "source": str(args.scenario),
               "robots": {name: json.loads(text) for name, text in outputs.items()},
               "certified": False, "reasons": [FLEET_NOT_COVERED]}
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        for name, text in outputs.items():
            print(f"robot {name}, as if alone:")
            print("\n".join(f"  {line}" for line in text.rstrip().splitlines()))
        print(f"{scenario.name}: {len(outputs)} robots: NOT CERTIFIED as a fleet")
        print(f"  - {FLEET_NOT_COVERED}")
    return EXIT_FAILED


def _single(scenario: Scenario, args: argparse.Namespace) -> int:
    if not resolve_law(scenario.controller.law).builtin:
        return _user_law(scenario, args)
    if scenario.controller.law == "blf_robust":
        return _robust_law(scenario, args)
    cert = certificate_for(scenario)
    failed = [c for c in cert.assumption_1 if not c.holds]
    if failed:  # the loader refuses these; kept so `check` can never certify such radii
        radii = {"desired_m": cert.desired_m, "auxiliary_m": cert.auxiliary_m,
                 "safety_m": cert.safety_m}
        raise ScenarioError("circles", radii, f"Assumption 1 requires {failed[0].text}")
    return _report(cert, format_certificate, scenario, args)


def _robust_law(scenario: Scenario, args: argparse.Namespace) -> int:
    """The certificate of law "blf_robust" (exit 0 only when ``certified``)."""
    return _report(robust_certificate_for(scenario), format_robust_certificate, scenario, args)


def _report(cert: Certificate | RobustCertificate, text: Callable[..., str], scenario: Scenario,
            args: argparse.Namespace) -> int:
    """Print a certificate as JSON (``--json``) or as ``text(cert, scenario)``; exit 0 only
    when it is ``certified``."""
    if args.json:
        out = {"scenario": scenario.name, "source": str(args.scenario), **cert.to_dict()}
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        print(text(cert, scenario))
    return EXIT_OK if cert.certified else EXIT_FAILED


def format_robust_certificate(cert: RobustCertificate, scenario: Scenario) -> str:
    """The guarded law's certificate as a short report: the paper's part, the guard's bound, the
    error bounds it assumes against the scenario's predicted errors, and what is measured."""
    p, s, e = cert.paper, cert.sensor, cert.prediction
    where = (f"radio {s.noise_std_m:g} m noise, {s.rate_hz:g} readings/s" if s.source == "radio"
             else f"MoCap range, {s.noise_std_m:g} m noise, {s.rate_hz:g} readings/s")
    lines = [
        f"{scenario.name}: law blf_robust (delta = {p.delta:g}, kappa = {p.kappa:g}; guard "
        f"Omega_g = {cert.guard_turn_rate_radps:g} rad/s, level r_s + m_g = "
        f"{cert.guard_level_m:g} m), V = {p.speed_mps:g} m/s",
        f"  range: {where}, latency {s.latency_s:g} s, estimator {s.kind}",
        "The paper's law outside C_a",
        f"  Assumption 1: {_yes(p.assumption_1_holds)}; delta <= Delta = {_num(p.Delta)}: "
        f"{_yes(p.delta_within_Delta)}; start in Theta (eta(0) = {_num(p.eta0)}): "
        f"{_yes(p.in_theta)}; {_wheel_bound(p)}: {_yes(p.wheel_bound_fits)}",
        "The guard inside C_a (proven for the unicycle, given the assumed error bounds)",
        f"  reaction {cert.reaction_s:.4f} s: turn from r_1 >= {cert.turn_start_range_m:.4f} m on "
        f"a circle of radius {cert.turn_radius_m:.4f} m: r >= {cert.turn_min_range_m:.4f} m",
        f"  near-tangent factor sqrt(1 - (eps_v/V)^2) = {cert.band_factor:.4f}; guaranteed "
        f"minimum range {cert.guaranteed_min_range_m:.4f} m >= r_s = {p.safety_m:g} m: "
        f"{_yes(cert.guard_bound_holds)}",
        f"  a turn ends clear of the target: {_yes(cert.turn_ends_clear)}; guard wheels "
        f"{cert.guard_wheel_speed_mps:.4f} m/s <= {p.wheel_limit_mps:.4f} m/s: "
        f"{_yes(cert.guard_wheels_fit)}",
        "Assumed error bounds (noise and lag together), against the scenario's prediction",
        f"  range: eps_r = {cert.range_error_m:g} m; predicted "
        f"{cert.predicted_range_error_m:.4f} m",
        f"  range rate: eps_v = {cert.rdot_error_mps:g} m/s (the bound tolerates up to "
        f"{cert.tolerated_rdot_error_mps:.4f} m/s); predicted "
        f"{cert.predicted_rdot_error_mps:.4f} m/s",
        f"  prediction: 3 x noise std ({e.range_std_m:.4g} m, {e.rdot_std_mps:.4g} m/s) + lag "
        f"(delay {e.range_lag_s:.4g} s, biases {e.range_accel_bias_s2:.4g} s^2 and "
        f"{e.rdot_lag_s:.4g} s per {cert.reference_accel_mps2:.4g} m/s^2 of range acceleration)",
        f"  from: {e.derivation}",
        f"  noise-free, the law tolerates a delay of {cert.tolerated_range_lag_s:.4g} s on r and "
        f"{cert.tolerated_rdot_lag_s:.4g} s on rdot",
        "Measured, not proven",
        *(f"  - {m}" for m in cert.measured),
        "CERTIFIED (given the assumed error bounds, which are predicted, not proven)"
        if cert.certified else "NOT CERTIFIED",
        *(f"  - {reason}" for reason in cert.reasons),
    ]
    return "\n".join(lines)


def _user_law(scenario: Scenario, args: argparse.Namespace) -> int:
    """The certificate of a user's law: its module's ``certify(scenario)``, or none."""
    law = scenario.controller.law
    try:
        cert = law_certificate(scenario)
    except LawError as error:  # certify raised, exited or returned a non-dict: not certified
        cert = {"certified": False, "reasons": [str(error)]}
    certified = bool(cert and cert.get("certified") is True)
    if args.json:
        out = {"scenario": scenario.name, "source": str(args.scenario), "law": law,
               "certificate": cert, "certified": certified}
        print(json.dumps(out, indent=2, default=str))
    elif cert is None:
        print(f"{scenario.name}: law {law}: no certificate for this law (its module offers no "
              "certify(scenario) function)")
    else:
        lines = [f"{scenario.name}: law {law}: certificate from its module's certify()"]
        lines += [f"  {key} = {value}" for key, value in cert.items()
                  if key not in ("certified", "reasons")]
        lines.append("CERTIFIED" if certified else "NOT CERTIFIED")
        lines += [f"  - {reason}" for reason in cert.get("reasons", ())]
        print("\n".join(lines))
    return EXIT_OK if certified else EXIT_FAILED


def _yes(flag: bool) -> str:
    return "yes" if flag else "NO"


def _num(value: float, digits: int = 4) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "undefined"


def _eigen(cert: Certificate) -> str:
    a, b = cert.eigenvalues
    if abs(a.imag) > 0:
        return f"{a.real:.4f} +- {abs(a.imag):.4f}i 1/s"
    return f"{a.real:.4f}, {b.real:.4f} 1/s"


def format_certificate(cert: Certificate, scenario: Scenario) -> str:
    """The certificate as a short human-readable report."""
    direction = "clockwise" if cert.direction == "cw" else "counter-clockwise"
    params = (f"delta = {cert.delta:g}, kappa = {cert.kappa:g}" if cert.law == "blf"
              else "baseline of Cao et al.")
    theta_deg = math.degrees(cert.theta0_cw_rad)
    lines = [
        f"{scenario.name}: law {cert.law} ({params}), {direction}, V = {cert.speed_mps:g} m/s",
        f"  radii r_d = {cert.desired_m:g} m, r_a = {cert.auxiliary_m:g} m, "
        f"r_s = {cert.safety_m:g} m; start r0 = {cert.r0_m:.4f} m, "
        f"bearing {math.degrees(cert.theta0_rad):.2f} deg",
        "Assumption 1",
        *(f"  ({c.name}) {c.text}: {_yes(c.holds)}" for c in cert.assumption_1),
        "Gain and delta bound (eq. gain_k, Theorem 2, Lemma 3)",
        f"  k = {_num(cert.k)} 1/m, beta = {_num(cert.beta)}, Delta = {_num(cert.Delta)}",
    ]
    if cert.law == "blf":
        lines += [
            f"  delta = {cert.delta:g} <= Delta: {_yes(cert.delta_within_Delta)}",
            "Initial condition in Theta (Theorem 1)",
            f"  r0 = {cert.r0_m:.4f} m >= r_a: {_yes(cert.in_theta_range)}",
            f"  bearing {theta_deg:.2f} deg (clockwise frame) in (0, 180) deg: "
            f"{_yes(cert.in_theta_bearing)}",
            f"  eta(0) = {_num(cert.eta0)} < delta: {_yes(cert.in_theta_eta)}; "
            f"W(0) = {_num(cert.W0)}",
            "Entries into the auxiliary circle (Theorem 6)",
            f"  kappa threshold k V delta^2 e^(-2 W(0)) = {_num(cert.kappa_threshold)}; "
            f"proven bound k V delta^2 = {_num(cert.kappa_single_entry_proven)}",
            f"  kappa = {cert.kappa:g}: {cert.entry_regime}",
            "Turn rate and wheels (Theorem 1(d))",
            f"  |Omega| <= {_num(cert.omega_bound_radps)} rad/s; {_wheel_bound(cert)} "
            f"(limit {cert.wheel_limit_mps:.4f} m/s, d_w = {cert.wheel_base_m:g} m): "
            f"{_yes(cert.wheel_bound_fits)}",
            f"  guaranteed minimum range {_num(cert.guaranteed_min_range_m)} m "
            f"(r_s = {cert.safety_m:g} m)",
        ]
    else:
        lines += [
            "Turn rate and wheels",
            f"  |Omega| <= 2 k V = {_num(cert.omega_bound_radps)} rad/s; wheels <= "
            f"{_num(cert.max_wheel_speed_bound_mps)} m/s (limit {cert.wheel_limit_mps:.4f} m/s)",
        ]
    lines += [
        "Linearisation at the desired circle (Theorem 5)",
        f"  eigenvalues {_eigen(cert)}",
        "CERTIFIED" if cert.certified else "NOT CERTIFIED",
        *(f"  - {reason}" for reason in cert.reasons),
    ]
    return "\n".join(lines)
