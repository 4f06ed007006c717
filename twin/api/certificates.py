"""``check``: a scenario's design certificate as a typed record, as ``twin check`` judges it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.control.certificate import Certificate
from twin.control.certificate_robust import RobustCertificate
from twin.scenario import Scenario


@dataclass(frozen=True)
class CheckResult:
    """What ``twin check`` reports for a scenario.

    Attributes:
        scenario: the scenario's name.
        law: ``controller.law`` as written.
        certified: the certificate holds (``twin check`` exits 0 exactly when this is true).
        certificate: the paper's ``Certificate`` for "blf" and "cao" (Assumption 1, k, Delta,
            eta(0), W(0), Theta, the kappa threshold of Theorem 6, the turn-rate bound and the
            wheel speeds it implies, eigenvalues), the ``RobustCertificate`` for "blf_robust",
            None for a user's law.
        data: the certificate as ``twin check --json`` prints it (a user's law: what its
            module's ``certify(scenario)`` returned; None when it offers none).
        reasons: why it is not certified, in words.
    """

    scenario: str
    law: str
    certified: bool
    certificate: Certificate | RobustCertificate | None = field(repr=False)
    data: Mapping[str, Any] | None = field(repr=False)
    reasons: tuple[str, ...] = ()


def check(scenario: Scenario | str | Path) -> CheckResult:
    """The design certificate of ``scenario`` (a ``Scenario``, a file or a shipped name)."""
    from twin.api.scenarios import load_scenario
    from twin.law.reference import resolve_law
    from twin.scenario.design import certificate_for, law_certificate, robust_certificate_for

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    law = scenario.controller.law
    if resolve_law(law).builtin:
        robust = law == "blf_robust"
        cert = robust_certificate_for(scenario) if robust else certificate_for(scenario)
        data = cert.to_dict()
        return CheckResult(scenario.name, law, bool(cert.certified), cert, data,
                           tuple(str(r) for r in data.get("reasons", ())))
    data = law_certificate(scenario)
    certified = bool(data and data.get("certified") is True)
    reasons = tuple(str(r) for r in (data or {}).get("reasons", ()))
    if data is None:
        reasons = ("its module offers no certify(scenario) function",)
    return CheckResult(scenario.name, law, certified, None, data, reasons)
