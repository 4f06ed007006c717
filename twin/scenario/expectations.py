"""``[expect]``: bounds on summary fields that turn a scenario into a CI gate.

Syntax, one line per summary field (dotted names reach into nested fields)::

    [expect]
    safe = true                                 # equality with a literal (bool, int, string)
    aux_entries = { min = 2 }                   # inclusive lower bound
    max_wheel_speed_mps = { max = 0.8137 }      # inclusive upper bound
    final_range_m = { min = 0.98, max = 1.02 }  # both
    final_turn_rate_radps = { approx = -0.6, tol = 0.01 }
    "certificate.certified" = true
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from twin.errors import ScenarioError

BOUND_KEYS = ("min", "max", "eq", "approx", "tol")

SUMMARY_FIELDS = (
    "min_range_m",
    "min_hull_range_m",
    "aux_entries",
    "final_range_m",
    "final_bearing_deg",
    "final_turn_rate_radps",
    "max_wheel_speed_mps",
    "max_wheel_cmd_mps",
    "saturated_fraction",
    "stale_frames",
    "watchdog_stops",
    "converged_at_s",
    "safe",
    "status",
    "safety_breaches",
    "barrier_breaches",
    "converged",
    "loop_period_mean_s",
    "loop_period_std_s",
    "loop_period_max_s",
    "certificate.certified",
    "duration_s",
    "range_error_rms_m",
    "range_rate_error_rms_mps",
)


@dataclass(frozen=True)
class Expectation:
    """One bound on a summary field; ``None`` bounds are unused."""

    field: str
    min: float | None = None
    max: float | None = None
    eq: Any = None
    approx: float | None = None
    tol: float | None = None

    def describe(self) -> str:
        parts = []
        if self.eq is not None:
            parts.append(f"== {self.eq!r}")
        if self.min is not None:
            parts.append(f">= {self.min:g}")
        if self.max is not None:
            parts.append(f"<= {self.max:g}")
        if self.approx is not None:
            parts.append(f"= {self.approx:g} +- {self.tol:g}")
        return f"{self.field} " + " and ".join(parts)

    def holds(self, value: Any) -> bool:
        if self.eq is not None:
            return value == self.eq
        if value is None or isinstance(value, (bool, str)):
            return False
        value = float(value)
        if not math.isfinite(value):
            return False
        if self.approx is not None and abs(value - self.approx) > self.tol:
            return False
        if self.min is not None and value < self.min:
            return False
        return not (self.max is not None and value > self.max)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(key, value, "must be a finite number")
    return float(value)


def _parse_one(field: str, spec: Any) -> Expectation:
    key = f"expect.{field}"
    if field not in SUMMARY_FIELDS:
        raise ScenarioError(key, spec, f"unknown summary field; known: {', '.join(SUMMARY_FIELDS)}")
    if not isinstance(spec, Mapping):
        if isinstance(spec, (list, dict)):
            raise ScenarioError(key, spec, "must be a literal or a table of min/max/eq/approx/tol")
        return Expectation(field, eq=spec)
    unknown = set(spec) - set(BOUND_KEYS)
    if unknown or not spec:
        raise ScenarioError(key, dict(spec), f"bounds must be some of {', '.join(BOUND_KEYS)}")
    low = _number(f"{key}.min", spec["min"]) if "min" in spec else None
    high = _number(f"{key}.max", spec["max"]) if "max" in spec else None
    if low is not None and high is not None and low > high:
        raise ScenarioError(key, dict(spec), "min must not exceed max")
    approx = _number(f"{key}.approx", spec["approx"]) if "approx" in spec else None
    tol = _number(f"{key}.tol", spec["tol"]) if "tol" in spec else None
    if (approx is None) != (tol is None) or (tol is not None and tol < 0):
        raise ScenarioError(key, dict(spec), "approx needs a tol >= 0 (and tol needs approx)")
    return Expectation(field, min=low, max=high, eq=spec.get("eq"), approx=approx, tol=tol)


def parse_expectations(table: Any) -> tuple[Expectation, ...]:
    """Validate an ``[expect]`` table into expectations (raises ``ScenarioError``)."""
    if not isinstance(table, Mapping):
        raise ScenarioError("expect", table, "must be a table")
    return tuple(_parse_one(field, spec) for field, spec in table.items())


def lookup(summary: Mapping[str, Any], dotted: str) -> Any:
    value: Any = summary
    for part in dotted.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return None
        value = value[part]
    return value


def evaluate(expectations: tuple[Expectation, ...], summary: Mapping[str, Any]) -> list[dict]:
    """Each expectation with the summary's value and whether it holds."""
    results = []
    for e in expectations:
        value = lookup(summary, e.field)
        results.append(
            {"field": e.field, "rule": e.describe(), "value": value, "pass": e.holds(value)}
        )
    return results
