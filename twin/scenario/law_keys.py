"""The ``controller.law`` and ``controller.params`` keys: the law resolves, and each kind of law
gets only the keys it reads (docs/laws.md)."""

from __future__ import annotations

from typing import Any

from twin.errors import ScenarioError
from twin.law.builtin import ROBUST_PARAM_KEYS, SPACED_PARAM_KEYS
from twin.law.reference import resolve_law


def check_law_keys(table: dict[str, Any]) -> None:
    """The law reference resolves; params only for a user's law; delta/kappa only for the
    built-in ones (a user's law takes everything from [controller.params])."""
    law, params = table["law"], table["params"]
    resolve_law(law)
    if any(not isinstance(key, str) for key in params):
        raise ScenarioError("controller.params", params, "must be a table")
    if law == "blf_robust":
        check_robust_params(params)
        return
    if law == "blf_spaced":
        check_optional_params(law, SPACED_PARAM_KEYS, params)
        return
    if law in ("blf", "cao"):
        if params:
            raise ScenarioError("controller.params", params, f'must be empty for law = "{law}" '
                                "(its parameters are controller.delta and controller.kappa)")
        return
    for key in ("delta", "kappa"):
        if table[key] is not None:
            raise ScenarioError(f"controller.{key}", table[key], f"is read only by law = "
                                f'"blf", "blf_robust" and "blf_spaced"; law {law!r} takes its '
                                "parameters from [controller.params]")


def check_robust_params(params: dict[str, Any]) -> None:
    """``[controller.params]`` of law "blf_robust": only its optional keys, each a real number
    (the ranges are checked when the law is built, ``control.blf_robust.RobustBLFParams``)."""
    check_optional_params("blf_robust", ROBUST_PARAM_KEYS, params)


def check_optional_params(law: str, keys: tuple[str, ...], params: dict[str, Any]) -> None:
    """``[controller.params]`` of a built-in law with optional keys: only ``keys``, each a real
    number (the ranges are checked when the law is built)."""
    for key, value in params.items():
        if key not in keys:
            raise ScenarioError(f"controller.params.{key}", value, 'is not a key of law = '
                                f'"{law}" (its keys: {", ".join(keys)})')
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"controller.params.{key}", value, "must be a number")
