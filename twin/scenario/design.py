"""Glue from a validated ``Scenario`` to the paper's maths: certificate, law, reference model."""

from __future__ import annotations

import math
from typing import Any

from twin.control.blf import DEFAULT_BARRIER_FLOOR, BLFParams
from twin.control.certificate import Certificate, certify
from twin.control.reference import ReferenceTrajectory, simulate_reference
from twin.errors import LawError
from twin.law.binding import bind_law
from twin.law.builtin import BLFLaw
from twin.law.reference import resolve_law
from twin.robot.hardware import MAX_WHEEL_SPEED_MPS, WHEEL_BASE_M
from twin.scenario.config import Scenario


def _optional(value: float) -> float | None:
    """The loader stores an absent delta / kappa (allowed for law = "cao") as NaN."""
    return None if value is None or math.isnan(value) else float(value)


def certificate_for(scenario: Scenario) -> Certificate:
    """The design certificate of a scenario on a Khepera IV (d_w, wheel limit from hardware.py)."""
    c = scenario.controller
    return certify(
        scenario.circles,
        scenario.robot.speed_mps,
        _optional(c.delta),
        _optional(c.kappa),
        scenario.initial_range_m,
        scenario.initial_bearing_rad,
        direction=c.direction,
        law=c.law,
        barrier_floor=DEFAULT_BARRIER_FLOOR if c.barrier_floor is None else c.barrier_floor,
        wheel_base_m=WHEEL_BASE_M,
        wheel_limit_mps=MAX_WHEEL_SPEED_MPS,
    )


def law_certificate(scenario: Scenario) -> dict[str, Any] | None:
    """The scenario's certificate as a dict: the paper's for "blf" and "cao" (``certify``), the
    law module's ``certify(scenario)`` for a user's law, None when its module offers none.
    ``LawError`` when the module's ``certify`` raises or returns something other than a dict."""
    spec = resolve_law(scenario.controller.law)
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
