"""``controller.law`` -> the law object: "blf", "cao" or "package.module:attribute".

A user's module is imported like any other (``importlib``), so its folder must be on
``sys.path``: on ``PYTHONPATH`` for ``twin`` and for every sweep worker (Dask workers too, which
are started separately). Every failure is ``ScenarioError("controller.law", reference, rule)``.
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from twin.errors import ScenarioError
from twin.law.builtin import BUILTIN_LAWS
from twin.law.guard import guard_certify
from twin.law.session import registered_law

KEY = "controller.law"
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MODULE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


@dataclass(frozen=True)
class LawSpec:
    """A resolved law: the callable or class, its diagnostics and its module's ``certify``.

    reference: as written in ``controller.law``; target: the function or class; is_class: built
    as ``target(params, context)``; diagnostics: the declared diagnostic names, in order;
    certify: the module's ``certify(scenario) -> dict`` or None; builtin: a ``BUILTIN_LAWS`` name.
    """

    reference: str
    target: Any
    is_class: bool
    diagnostics: tuple[str, ...]
    certify: Callable[[Any], dict] | None
    builtin: bool


def resolve_law(reference: Any) -> LawSpec:
    """Find the law ``reference`` names; ``ScenarioError`` naming the reference and the rule."""
    if not isinstance(reference, str):
        raise ScenarioError(KEY, reference, "must be a string")
    if reference in BUILTIN_LAWS:
        target = BUILTIN_LAWS[reference]
        return LawSpec(reference, target, True, target.diagnostics, None, True)
    session_law = registered_law(reference)
    if session_law is not None:
        return _spec(reference, session_law, None)
    module_name, sep, attribute = reference.partition(":")
    if not sep or not _MODULE.match(module_name) or not attribute:
        raise ScenarioError(KEY, reference,
                            'must be "blf", "cao" or "package.module:attribute"')
    try:
        module = importlib.import_module(module_name)
    except Exception as error:  # the module's own code may raise anything
        raise ScenarioError(KEY, reference, f"cannot import module {module_name!r} "
                            f"({type(error).__name__}: {error}); is its folder on PYTHONPATH?"
                            ) from None
    target: Any = module
    for part in attribute.split("."):
        if not _NAME.match(part) or not hasattr(target, part):
            raise ScenarioError(KEY, reference,
                                f"module {module_name!r} has no attribute {attribute!r}")
        target = getattr(target, part)
    if not callable(target):
        raise ScenarioError(KEY, reference, f"{attribute!r} is a {type(target).__name__}, not a "
                            "law: give a function law(m) or a class Law(params, context)")
    certify = getattr(module, "certify", None)
    return _spec(reference, target, guard_certify(certify) if callable(certify) else None)


def _spec(reference: str, target: Any, certify: Callable[[Any], dict] | None) -> LawSpec:
    return LawSpec(reference, target, inspect.isclass(target), _diagnostics(reference, target),
                   certify, False)


def _diagnostics(reference: str, target: Any) -> tuple[str, ...]:
    names = getattr(target, "diagnostics", ())
    ok = isinstance(names, (tuple, list)) and all(
        isinstance(n, str) and _NAME.match(n) for n in names
    )
    if not ok or len(set(names)) != len(names):
        raise ScenarioError(KEY, reference, f"its diagnostics = {names!r} must be a tuple of "
                            "distinct identifiers (the trace columns law_<name>)")
    return tuple(names)
