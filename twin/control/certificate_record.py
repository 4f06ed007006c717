"""The design certificate's result record, ``Certificate``, and its JSON form."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from twin.control.circles import Condition


@dataclass(frozen=True)
class Certificate:
    """Result of ``certify``; NaN marks a quantity that is undefined for the given inputs.

    Units: radii, ranges [m]; speeds [m/s]; angles [rad]; turn rates, kappa, eigenvalues [1/s];
    k [1/m]; beta, Delta, delta, eta, W dimensionless.
    """

    law: str
    direction: str
    desired_m: float
    auxiliary_m: float
    safety_m: float
    speed_mps: float
    delta: float
    kappa: float
    r0_m: float
    theta0_rad: float
    theta0_cw_rad: float
    assumption_1: tuple[Condition, ...]
    assumption_1_holds: bool
    k: float
    beta: float
    Delta: float
    delta_within_Delta: bool  # noqa: N815 (the paper's Delta)
    phi_ra: float
    phi0: float
    eta0: float
    W0: float
    in_theta_range: bool
    in_theta_bearing: bool
    in_theta_eta: bool
    in_theta: bool
    kappa_threshold: float
    theorem6_single_entry: bool
    kappa_single_entry_proven: float
    single_entry_proven: bool
    guaranteed_min_range_m: float
    omega_bound_radps: float
    equilibrium_turn_rate_radps: float
    wheel_base_m: float
    wheel_limit_mps: float
    max_wheel_speed_bound_mps: float
    wheel_bound_fits: bool
    eigenvalues: tuple[complex, complex]
    eigenvalues_paper_formula: tuple[complex, complex]
    barrier_floor: float
    barrier_floor_inactive: bool
    certified: bool
    reasons: tuple[str, ...]

    @property
    def entry_regime(self) -> str:
        """Entries into C_a in words: "at most one" (proven), "at most one by Theorem 6 (not
        proven)", "possibly several", or "not applicable (...)" (Cao, or a start outside Theta)."""
        if self.law != "blf":
            return "not applicable (law cao)"
        if not self.in_theta:
            return "not applicable (start outside Theta)"
        if self.single_entry_proven:
            return "at most one"
        if self.theorem6_single_entry:
            return "at most one by Theorem 6 (not proven)"
        return "possibly several"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: plain floats (non-finite -> None), eigenvalues as [[re, im], ...],
        assumption_1 as a list of {name, text, holds, lhs, rhs}, reasons as a list of strings."""
        out: dict[str, Any] = {}
        for key, value in asdict(self).items():
            if key in ("eigenvalues", "eigenvalues_paper_formula"):
                out[key] = [[_plain(z.real), _plain(z.imag)] for z in value]
            elif key == "assumption_1":
                out[key] = [
                    {**c, "lhs": _plain(c["lhs"]), "rhs": _plain(c["rhs"])} for c in value
                ]
            elif key == "reasons":
                out[key] = list(value)
            else:
                out[key] = _plain(value)
        out["entry_regime"] = self.entry_regime
        return out


def _plain(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (float, np.floating, int)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value
