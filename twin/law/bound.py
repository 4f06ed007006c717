"""A law built for one run: params checked, ``reset()`` per run, outputs normalised.

A law may return
- a number: the turn rate Omega [rad/s];
- a pair ``(Omega, {name: value, ...})``;
- a ``LawResult``.
Omega must be a finite real number; the diagnostics mapping must hold exactly the names the law
declares (``diagnostics``), each a real number (NaN allowed). Anything else, or an exception
raised by the law, is a ``LawError`` naming the law and the tick time: the run ends with status
"error" and its logs so far.

Params the law rejects - its class constructor, or a function law's optional
``check_params(params)`` attribute, raising ``ValueError``, ``TypeError``, ``KeyError`` or
``ScenarioError`` - are ``ScenarioError("controller.params", params, rule)`` when it is built.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from math import isfinite
from numbers import Real
from types import MappingProxyType
from typing import Any

from twin.errors import LawError, ScenarioError
from twin.law.record import LawContext, LawResult, Measurement
from twin.law.reference import LawSpec

PARAMS_KEY = "controller.params"
_REJECTIONS = (ValueError, TypeError, KeyError, ScenarioError)


def frozen_params(params: Mapping[str, Any]) -> Mapping[str, Any]:
    """A read-only deep copy of a params table."""
    return MappingProxyType(copy.deepcopy(dict(params)))


class BoundLaw:
    """``spec`` built with ``params`` and ``context``; ``evaluate(m)`` runs it once."""

    def __init__(self, spec: LawSpec, params: Mapping[str, Any], context: LawContext) -> None:
        self.spec, self.context = spec, context
        self.reference, self.names = spec.reference, spec.diagnostics
        self.params = frozen_params(params)
        self.r_a = context.circles.auxiliary_m
        try:
            if spec.is_class:
                self.law = spec.target(self.params, context)
            else:
                self.law = spec.target
                check = getattr(spec.target, "check_params", None)
                if callable(check):
                    check(self.params)
        except _REJECTIONS as error:
            rule = error.rule if isinstance(error, ScenarioError) else str(error)
            raise ScenarioError(PARAMS_KEY, dict(self.params),
                                f"rejected by law {spec.reference!r}: {rule}") from None
        self._reset = getattr(self.law, "reset", None) if spec.is_class else None
        if spec.is_class and not callable(self._reset):
            raise ScenarioError("controller.law", spec.reference,
                                "a class law needs a reset() method (it is called once per run)")
        self.nan_diagnostics = (math.nan,) * len(self.names)

    def reset(self) -> None:
        """Start of a run: the class law's ``reset()`` (a function law has no state)."""
        if self._reset is not None:
            self._reset()

    def evaluate(self, m: Measurement) -> tuple[float, float, bool, bool, tuple[float, ...]]:
        """(Omega [rad/s], eta, inside_aux, barrier_breach, diagnostics in declared order)."""
        try:
            out = self.law(m)
        except Exception as error:
            raise LawError(self.reference, error, f"raised at t = {m.t_s:.6f} s: "
                           f"{type(error).__name__}: {error}") from error
        if isinstance(out, LawResult):  # the built-in laws' result, every tick
            omega, diagnostics, eta, inside, breach = out
        else:
            eta, inside, breach, diagnostics = math.nan, None, False, None
            if isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], Mapping):
                omega, diagnostics = out
            else:
                omega = out
        if type(omega) is not float and (isinstance(omega, bool) or not isinstance(omega, Real)):
            omega = math.nan  # refused below, as a non-finite turn rate is
        if not isfinite(omega):
            raise LawError(self.reference, out, f"at t = {m.t_s:.6f} s: the turn rate must be a "
                           "finite number [rad/s] (or (turn_rate, {name: value}), or LawResult)")
        if inside is None:
            inside = m.range_m < self.r_a
        values = () if not diagnostics and not self.names else self._values(diagnostics, m)
        return float(omega), float(eta), bool(inside), bool(breach), values

    def _values(self, diagnostics: Mapping[str, float] | None, m: Measurement) -> tuple:
        if diagnostics is None or set(diagnostics) != set(self.names):
            got = sorted(diagnostics) if diagnostics else []
            raise LawError(self.reference, got, f"at t = {m.t_s:.6f} s: diagnostics must have "
                           f"exactly the declared names {list(self.names)}")
        try:
            return tuple(float(diagnostics[name]) for name in self.names)
        except (TypeError, ValueError):
            raise LawError(self.reference, dict(diagnostics), f"at t = {m.t_s:.6f} s: "
                           "diagnostic values must be real numbers") from None


def build_law(spec: LawSpec, params: Mapping[str, Any], context: LawContext) -> BoundLaw:
    """``BoundLaw(spec, params, context)``; see the class."""
    return BoundLaw(spec, params, context)
