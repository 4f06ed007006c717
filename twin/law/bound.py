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
``ScenarioError`` - are ``ScenarioError("controller.params", params, rule)`` when it is built;
anything else its constructor raises (``SystemExit`` too) is ``ScenarioError("controller.law",
reference, ...)``: the law's fault, before any work. Every call into the user's code goes through
``guard.call_user`` (``SystemExit``, ``GeneratorExit`` and a fork are the law's errors, not the
process's end), and a user's reference must name a Python function or class
(``guard.check_law_target``: ``builtins:id`` is refused).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from math import isfinite
from numbers import Real
from types import MappingProxyType
from typing import Any

from twin.errors import LawError, LawFailedError, ScenarioError
from twin.law.guard import UserCodeExit, call_user, check_law_target
from twin.law.record import LawContext, LawResult, Measurement
from twin.law.reference import LawSpec

PARAMS_KEY = "controller.params"
LAW_KEY = "controller.law"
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
        if not spec.builtin:
            check_law_target(LAW_KEY, spec.reference, spec.target)
        self.law = self._build(spec, context)
        self._reset = getattr(self.law, "reset", None) if spec.is_class else None
        if spec.is_class and not callable(self._reset):
            raise ScenarioError("controller.law", spec.reference,
                                "a class law needs a reset() method (it is called once per run)")
        self.nan_diagnostics = (math.nan,) * len(self.names)

    def _build(self, spec: LawSpec, context: LawContext) -> Any:
        """The class law built with the params (a function law: itself, its params checked)."""
        try:
            if spec.is_class:
                return call_user(spec.target, self.params, context)
            check = getattr(spec.target, "check_params", None)
            if callable(check):
                call_user(check, self.params)
            return spec.target
        except _REJECTIONS as error:
            rule = error.rule if isinstance(error, ScenarioError) else str(error)
            raise ScenarioError(PARAMS_KEY, dict(self.params),
                                f"rejected by law {spec.reference!r}: {rule}") from None
        except Exception as error:  # the law's own code: its fault, not the twin's
            raise ScenarioError(LAW_KEY, spec.reference, "the law failed while being built: "
                                f"{_what(error)}") from None

    def reset(self) -> None:
        """Start of a run: the class law's ``reset()`` (a function law has no state);
        ``LawError`` when it raises (or exits)."""
        if self._reset is not None:
            try:
                call_user(self._reset)
            except Exception as error:
                raise LawFailedError(self.reference, error, f"its reset() {_what(error)}"
                                     ) from None

    def evaluate(self, m: Measurement) -> tuple[float, float, bool, bool, tuple[float, ...]]:
        """(Omega [rad/s], eta, inside_aux, barrier_breach, diagnostics in declared order)."""
        try:
            out = call_user(self.law, m)
        except Exception as error:
            raise LawFailedError(self.reference, error,
                                 f"at t = {m.t_s:.6f} s it {_what(error)}") from None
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


def _what(error: Exception) -> str:
    """What the user's code did, in words: "called sys.exit(7)", "raised ValueError: boom"."""
    if isinstance(error, UserCodeExit):
        return error.what
    text = " ".join(str(error).split())
    return f"raised {type(error).__name__}" + (f": {text}" if text else "")


def build_law(spec: LawSpec, params: Mapping[str, Any], context: LawContext) -> BoundLaw:
    """``BoundLaw(spec, params, context)``; see the class."""
    return BoundLaw(spec, params, context)
