"""Typed fields of a raw scenario table: type checks, defaults, and the simple range rules.

Every failure is ``ScenarioError(key, value, rule)``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

from twin.errors import ScenarioError
from twin.scenario.schema import REQUIRED, SCHEMA


def _utf8(dotted: str, value: str) -> str:
    """A string must be writable as UTF-8 (``--set name=$'\\xff'`` arrives as a lone surrogate)."""
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise ScenarioError(dotted, value, "must be valid UTF-8 text") from None
    return value


def typed(dotted: str, value: Any, kind: type | tuple[type, ...]) -> Any:
    """``value`` checked against ``kind`` (float: a finite number, int: not a bool)."""
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(dotted, value, "must be a number")
        if not math.isfinite(value):
            raise ScenarioError(dotted, value, "must be finite")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(dotted, value, "must be an integer")
        return value
    if not isinstance(value, kind):
        what = "table" if kind is dict else kind.__name__
        raise ScenarioError(dotted, value, f"must be a {what}")
    if isinstance(value, str):
        return _utf8(dotted, value)
    return value


def section(raw: Mapping[str, Any], name: str) -> dict[str, Any]:
    """Type-check one section and fill its defaults (``None`` = absent optional key)."""
    table = raw if name == "" else raw.get(name, {})
    if not isinstance(table, Mapping):
        raise ScenarioError(name, table, "must be a table")
    schema = SCHEMA[name]
    for key in table:
        if name == "" and key in SCHEMA and key != "":
            continue
        if name == "" and key == "expect":
            continue
        if key not in schema:
            dotted = f"{name}.{key}" if name else key
            where = f"[{name}]" if name else "the top level"
            raise ScenarioError(
                dotted, table[key], f"unknown key; {where} has: {', '.join(schema)}"
            )
    out: dict[str, Any] = {}
    for key, (kind, default) in schema.items():
        dotted = f"{name}.{key}" if name else key
        if key in table:
            out[key] = typed(dotted, table[key], kind)
        elif default is REQUIRED:
            raise ScenarioError(dotted, None, "is required")
        else:
            out[key] = default if isinstance(default, _IMMUTABLE) else copy.deepcopy(default)
    return out


_IMMUTABLE = (int, float, str, bool, type(None), tuple)


def positive(dotted: str, value: float) -> None:
    if not value > 0:
        raise ScenarioError(dotted, value, "must be > 0")


def non_negative(dotted: str, value: float) -> None:
    if value < 0:
        raise ScenarioError(dotted, value, "must be >= 0")


def at_most(dotted: str, value: float, limit: float, unit: str, why: str) -> None:
    """``value <= limit``, else ``ScenarioError`` naming the limit and why it exists."""
    if value > limit:
        raise ScenarioError(dotted, value, f"must be <= {limit:g} {unit} ({why})")


def one_form(robot: dict[str, Any], forms: tuple[tuple[str, ...], ...], what: str) -> int:
    """Index of the one alternative form of ``robot`` keys given (position or direction)."""
    given = [i for i, keys in enumerate(forms) if any(robot[k] is not None for k in keys)]
    names = " or ".join("/".join(keys) for keys in forms)
    if len(given) != 1:
        shown = {k: robot[k] for keys in forms for k in keys if robot[k] is not None}
        raise ScenarioError(f"robot.{what}", shown or None, f"give exactly one of {names}")
    for key in forms[given[0]]:
        if robot[key] is None:
            raise ScenarioError(
                f"robot.{key}", None, f"is required with {'/'.join(forms[given[0]])}"
            )
    return given[0]


FORBIDDEN_NAME_CHARS = '/\\:*?"<>|'


def folder_name(dotted: str, value: str) -> str:
    """A scenario or sweep name becomes a folder under the output root: non-empty, none of
    ``/ \\ : * ? " < > |`` or control characters, not ``.`` or ``..`` (it cannot escape)."""
    bad = (not value.strip() or value.strip() in (".", "..")
           or any(ch in value for ch in FORBIDDEN_NAME_CHARS)
           or any(ord(ch) < 32 or ord(ch) == 127 for ch in value))
    if bad:
        raise ScenarioError(dotted, value, "must be non-empty and usable as a folder name (no "
                            "path separators, none of :*?\"<>|, not . or ..)")
    return _utf8(dotted, value)
