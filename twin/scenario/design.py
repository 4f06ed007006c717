"""Glue from a validated ``Scenario`` to the paper's maths: certificate, law, reference model."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from twin.control.blf import DEFAULT_BARRIER_FLOOR, BLFParams
from twin.control.certificate import Certificate, certify
from twin.control.certificate_robust import (
    Plant,
    RobustCertificate,
    SensorModel,
    certify_robust,
)
from twin.control.reference import ReferenceTrajectory, simulate_reference
from twin.errors import LawError
from twin.law.binding import bind_law
from twin.law.builtin import BLFLaw, RobustBLFLaw
from twin.law.reference import resolve_law
from twin.robot.hardware import MAX_WHEEL_SPEED_MPS, WHEEL_BASE_M
from twin.scenario.config import Scenario


def _optional(value: float) -> float | None:
    """The loader stores an absent delta / kappa (allowed for law = "cao") as NaN."""
    return None if value is None or math.isnan(value) else float(value)


MOVING_TARGET_REASON = ("the target moves (target.motion = {motion!r}): the paper's analysis, "
                        "and this certificate, assume a still target; safety is measured only")
"""Why no certificate holds for a moving target (``docs/moving-target.md``)."""


def _still_target_only(cert, scenario: Scenario):
    """``cert`` as it stands for a still target; for a moving one, not certified with the reason
    added (every quantity stays the still-target analysis's, for reference)."""
    motion = scenario.target.motion
    if motion == "still":
        return cert
    return dataclasses.replace(cert, certified=False, reasons=(
        *cert.reasons, MOVING_TARGET_REASON.format(motion=motion)))


SPACED_REASON = ('law "blf_spaced" is not certified: the figures are the paper\'s law\'s ("blf"), '
                 "which blf_spaced is while no neighbour is near; its outer lane (r_d + lane_m) "
                 "is not covered (docs/fleet-finding.md)")


def certificate_for(scenario: Scenario) -> Certificate:
    """The design certificate of a scenario on a Khepera IV (d_w, wheel limit from hardware.py);
    never certified for a moving target (``MOVING_TARGET_REASON``), nor for law "blf_spaced"
    (``SPACED_REASON``: the paper's law's figures, for reference)."""
    cert = _still_target_only(_paper_certificate(scenario), scenario)
    if scenario.controller.law != "blf_spaced":
        return cert
    return dataclasses.replace(cert, certified=False, reasons=(SPACED_REASON, *cert.reasons))


def _paper_certificate(scenario: Scenario) -> Certificate:
    c = scenario.controller
    return certify(
        scenario.circles,
        scenario.robot.speed_mps,
        _optional(c.delta),
        _optional(c.kappa),
        scenario.initial_range_m,
        scenario.initial_bearing_rad,
        direction=c.direction,
        law="blf" if c.law == "blf_spaced" else c.law,
        barrier_floor=DEFAULT_BARRIER_FLOOR if c.barrier_floor is None else c.barrier_floor,
        wheel_base_m=WHEEL_BASE_M,
        wheel_limit_mps=MAX_WHEEL_SPEED_MPS,
    )


def sensor_model(scenario: Scenario) -> SensorModel:
    """The range the law gets, as ``certify_robust`` models it: the reading's noise, rate and
    latency from ``[ranging]`` (radio) or ``[mocap]`` (MoCap range; the estimator sees
    min(mocap.rate_hz, controller.rate_hz) readings per second), the estimator's tuning from
    ``[estimator]``, the radio's bias bound |bias_m| + |scale_error| r_a, and its outliers and
    losses named as what the model leaves out."""
    rg, est = scenario.ranging, scenario.estimator
    if rg.source == "radio":
        sigma, rate, latency = rg.noise_std_m, rg.rate_hz, rg.latency_s
        bias = abs(rg.bias_m) + abs(rg.scale_error) * scenario.circles.auxiliary_m
        left_out = [f"{name} = {value:g}" for name, value in (
            ("ranging.outlier_probability", rg.outlier_probability),
            ("ranging.loss_probability", rg.loss_probability)) if value > 0]
    else:
        m = scenario.mocap
        sigma, rate = m.position_noise_m, min(m.rate_hz, scenario.controller.rate_hz)
        latency, bias, left_out = m.latency_s, 0.0, []
        if m.dropout_rate > 0:
            left_out.append(f"mocap.dropout_rate = {m.dropout_rate:g}")
    return SensorModel(est.kind, sigma, rate, latency, accel_std_mps2=est.accel_std_mps2,
                       filter_noise_std_m=est.noise_std_m, window_s=est.window_s, bias_m=bias,
                       unmodelled=", ".join(left_out), source=rg.source)


def robust_certificate_for(scenario: Scenario) -> RobustCertificate:
    """The certificate of law "blf_robust" for a scenario (``control.certificate_robust``): its
    params as the controller's law holds them, the Khepera IV's wheels, the scenario's loop,
    link and range sensor."""
    law = bind_law(scenario).law
    if not isinstance(law, RobustBLFLaw):
        raise ValueError(f"robust_certificate_for: the scenario's law is "
                         f"{scenario.controller.law!r}")
    model = scenario.robot_model
    plant = Plant(1.0 / scenario.controller.rate_hz, scenario.link.latency_s, WHEEL_BASE_M,
                  MAX_WHEEL_SPEED_MPS, model.wheel_accel_limit_radps2 * model.wheel_radius_m)
    return _still_target_only(
        certify_robust(law.params, scenario.initial_range_m, scenario.initial_bearing_rad,
                       plant, sensor_model(scenario)), scenario)


def law_certificate(scenario: Scenario) -> dict[str, Any] | None:
    """The scenario's certificate as a dict: the paper's for "blf" and "cao" (``certify``), the
    law module's ``certify(scenario)`` for a user's law, None when its module offers none.
    ``LawError`` when the module's ``certify`` raises or returns something other than a dict."""
    spec = resolve_law(scenario.controller.law)
    if scenario.controller.law == "blf_robust":
        return robust_certificate_for(scenario).to_dict()
    if spec.builtin:
        return certificate_for(scenario).to_dict()
    if spec.certify is None:
        return None
    try:
        out = spec.certify(scenario)
    except Exception as error:
        raise LawError(spec.reference, error, f"its module's certify(scenario) raised "
                       f"{type(error).__name__}: {error}") from None
    if not isinstance(out, dict):
        raise LawError(spec.reference, out, "its module's certify(scenario) must return a dict")
    return out


def blf_params_for(scenario: Scenario) -> BLFParams:
    """The BLF law's parameters of a scenario (``controller.law = "blf"``) exactly as its
    controller's law holds them: the law built through ``law.binding.bind_law`` (``law_params``
    -> ``BLFLaw``), the one path both loops take; ``ValueError`` for another law."""
    law = bind_law(scenario).law
    if not isinstance(law, BLFLaw):
        raise ValueError(f"blf_params_for: the scenario's law is {scenario.controller.law!r}")
    return law.params


def reference_for(scenario: Scenario, dt_s: float = 1e-3) -> ReferenceTrajectory:
    """The ideal trajectory of a scenario over its duration (the "theory" curve), RK4 step dt_s [s].

    x_m, y_m of the result are relative to the target; add ``scenario.target`` for world frame.
    """
    c = scenario.controller
    return simulate_reference(
        c.law,
        scenario.circles,
        scenario.robot.speed_mps,
        scenario.initial_range_m,
        scenario.initial_bearing_rad,
        scenario.duration_s,
        delta=_optional(c.delta),
        kappa=_optional(c.kappa),
        direction=c.direction,
        dt_s=dt_s,
        gamma0_rad=scenario.initial_los_rad,
    )
