"""``--set section.key=value`` overrides, applied to a raw scenario dict before validation."""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from typing import Any

import tomllib

from twin.errors import ScenarioError
from twin.scenario.schema import POSITION_FORMS, SCHEMA, SECTIONS

PARAMS_PREFIX = "controller.params."
"""``--set controller.params.<name>=value`` sets one key of a user law's params table."""
UNSET_PREFIX = "unset:"
"""An override item ``unset:section.key`` (``--unset section.key``) removes the key."""


class _Unset:
    """The value of an override that removes its key (``--unset``); one instance, also after
    pickling (a sweep's runs carry it to their worker processes)."""

    def __repr__(self) -> str:
        return "<unset>"

    def __reduce__(self) -> str:
        return "UNSET"


UNSET = _Unset()


def unset_item(key: str) -> str:
    """The override item of ``--unset KEY``."""
    return UNSET_PREFIX + key


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["controller.kappa=0.05", "controller.law=cao"]`` -> ``{"controller.kappa": 0.05, ...}``.

    The value is parsed as a TOML value; a bare word that is not valid TOML is taken as a string.
    """
    out: dict[str, Any] = {}
    for item in items:
        if item.startswith(UNSET_PREFIX):
            key = item[len(UNSET_PREFIX):].strip()
            if not key or "=" in key:
                raise ScenarioError("--unset", key, "give the dotted key alone, e.g. "
                                    "--unset controller.delta")
            out.pop(key, None)  # a later --unset wins over an earlier --set, in order
            out[key] = UNSET
            continue
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(item, None, "an override must look like section.key=value")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        out.pop(key, None)
        out[key] = value
    return out


def _split_key(dotted: str, value: Any = None) -> tuple[str, str]:
    if dotted.startswith("expect.") and len(dotted) > len("expect."):
        return "expect", dotted[len("expect."):]  # summary fields may be dotted themselves
    section, _, key = dotted.rpartition(".")
    if section not in SCHEMA:
        raise ScenarioError(
            dotted, value, f"unknown section {section!r}; known: {', '.join(SECTIONS)}"
        )
    if key not in SCHEMA[section] and section != "expect":
        known = ", ".join(SCHEMA[section])
        raise ScenarioError(dotted, value, f"unknown key; [{section or 'top level'}] has: {known}")
    return section, key


def _to_polar(raw: dict[str, Any]) -> None:
    robot, target = raw.setdefault("robot", {}), raw.get("target", {})
    if "x_m" in robot and "y_m" in robot:
        dx = float(robot.pop("x_m")) - float(target.get("x_m", 0.0))
        dy = float(robot.pop("y_m")) - float(target.get("y_m", 0.0))
        robot["range_m"], robot["angle_deg"] = math.hypot(dx, dy), math.degrees(math.atan2(dy, dx))


def _to_cartesian(raw: dict[str, Any]) -> None:
    robot, target = raw.setdefault("robot", {}), raw.get("target", {})
    if "range_m" in robot and "angle_deg" in robot:
        r, a = float(robot.pop("range_m")), math.radians(float(robot.pop("angle_deg")))
        robot["x_m"] = float(target.get("x_m", 0.0)) + r * math.cos(a)
        robot["y_m"] = float(target.get("y_m", 0.0)) + r * math.sin(a)


def apply_overrides(raw: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of ``raw`` with dotted-key overrides applied.

    An override of one form of the robot's position or direction replaces the other form: the file's
    (x_m, y_m) is first converted to (range_m, angle_deg) around the target, or the reverse, so a
    single polar key can be overridden on a file that gives Cartesian coordinates.
    """
    return apply_in_place(copy.deepcopy(dict(raw)), overrides)


def apply_in_place(merged: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``apply_overrides`` without the copy: ``merged`` (and the sections the overrides touch)
    are changed in place and returned. A sweep's check copies only those sections per run."""
    for dotted, value in overrides.items():
        if value is UNSET:
            _remove(merged, dotted)
            continue
        if dotted.startswith(PARAMS_PREFIX) and len(dotted) > len(PARAMS_PREFIX):
            params = merged.setdefault("controller", {}).setdefault("params", {})
            if not isinstance(params, dict):
                raise ScenarioError("controller.params", params, "must be a table")
            params[dotted[len(PARAMS_PREFIX):]] = value  # a user law's own key: it checks it
            continue
        section, key = _split_key(dotted, value)
        if section == "robot":
            if key in POSITION_FORMS[1]:
                _to_polar(merged)
            elif key in POSITION_FORMS[0]:
                _to_cartesian(merged)
            elif key in ("bearing_deg", "heading_deg"):
                other = "heading_deg" if key == "bearing_deg" else "bearing_deg"
                merged.setdefault("robot", {}).pop(other, None)
        table = merged if section == "" else merged.setdefault(section, {})
        if not isinstance(table, dict):
            raise ScenarioError(section, table, "must be a table")
        table[key] = value
    return merged


def touched_sections(keys: Sequence[str]) -> frozenset[str]:
    """The sections (``""``: the top level) that overrides of ``keys`` change, ``robot`` and
    ``target`` together (a position override converts the robot's other form)."""
    out: set[str] = set()
    for dotted in keys:
        if dotted.startswith(PARAMS_PREFIX):
            out.add("controller")
            continue
        section = "expect" if dotted.startswith("expect.") else dotted.rpartition(".")[0]
        out.add(section)
        if section in ("robot", "target"):
            out.update(("robot", "target"))
    return frozenset(out)


def _remove(merged: dict[str, Any], dotted: str) -> None:
    """``--unset``: drop a known key (absent already: nothing to do); an unknown one is an
    error, as for ``--set``, so a typo is not silently ignored."""
    if dotted.startswith(PARAMS_PREFIX) and len(dotted) > len(PARAMS_PREFIX):
        params = merged.get("controller", {}).get("params", {})
        if isinstance(params, dict):
            params.pop(dotted[len(PARAMS_PREFIX):], None)
        return
    section, key = _split_key(dotted, UNSET)
    table = merged if section == "" else merged.get(section, {})
    if isinstance(table, dict):
        table.pop(key, None)
