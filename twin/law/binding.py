"""A scenario's law: its params, its context, and the law built for it.

``scenario`` is a ``twin.scenario.Scenario`` (not imported: the scenario layer sits above this
one). For the built-in laws the params come from ``controller.delta`` / ``controller.kappa`` (and
``controller.barrier_floor``, when given; for "blf_robust" also its optional keys in
``[controller.params]``); for a user's law from ``[controller.params]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from twin.law.bound import BoundLaw
from twin.law.record import LawContext
from twin.law.reference import resolve_law


def law_params(scenario: Any) -> Mapping[str, Any]:
    """The params handed to the scenario's law."""
    c = scenario.controller
    if c.law in ("blf", "blf_robust", "blf_spaced"):  # [controller.params] is empty for "blf"
        floor = {} if c.barrier_floor is None else {"barrier_floor": c.barrier_floor}
        return {"delta": c.delta, "kappa": c.kappa, **floor, **c.params}
    if c.law == "cao":
        return {}
    return c.params


def law_context(scenario: Any) -> LawContext:
    """The fixed context a class law is built with."""
    c = scenario.controller
    return LawContext(circles=scenario.circles, speed_mps=scenario.robot.speed_mps,
                      direction=c.direction, rate_hz=c.rate_hz, bearing_source=c.bearing_source,
                      seed=scenario.seed)


def bind_law(scenario: Any) -> BoundLaw:
    """The scenario's law, resolved and built (not yet reset); ``ScenarioError`` for a bad
    reference or params the law rejects."""
    return BoundLaw(resolve_law(scenario.controller.law), law_params(scenario),
                    law_context(scenario))


def law_columns(scenario: Any) -> tuple[str, ...]:
    """The names of the law's diagnostics, in order (the trace columns ``law_<name>``)."""
    return resolve_law(scenario.controller.law).diagnostics


def law_summary(law: BoundLaw) -> dict[str, Any]:
    """What ``summary.json`` and the recordings say about the law that ran: its reference,
    the params it was built with (``law.params``, the very mapping it holds), its diagnostics."""
    return {"reference": law.reference, "builtin": law.spec.builtin, "params": dict(law.params),
            "diagnostics": list(law.names)}


def scenario_law_summary(scenario: Any) -> dict[str, Any]:
    """``law_summary`` of the law a scenario asks for, without building it (a run that ended
    before its controller was built; a caller that holds no bound law)."""
    c = scenario.controller
    spec = resolve_law(c.law)
    return {"reference": c.law, "builtin": spec.builtin, "params": dict(law_params(scenario)),
            "diagnostics": list(spec.diagnostics)}
