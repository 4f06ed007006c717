"""``--set section.key=value`` overrides, applied to a raw scenario dict before validation."""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from typing import Any

import tomllib

from twin.errors import ScenarioError
from twin.scenario.schema import (
    DIRECTION_FORMS,
    FLEET_SCHEMA,
    MEMBER_KEYS,
    MEMBER_SECTIONS,
    POSITION_FORMS,
    SCHEMA,
    SECTIONS,
    SHARED_KEYS,
)

PARAMS_PREFIX = "controller.params."
"""``--set controller.params.<name>=value`` sets one key of a user law's params table."""
DIRECTION_KEYS = ("bearing_deg", "heading_deg")
MEMBER_PREFIX = "robots."
"""``--set robots.<index>.<key>=value`` sets one key of member <index> (from 0) of [[robots]]."""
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
    if section == "fleet":
        if key not in FLEET_SCHEMA:
            known = ", ".join(FLEET_SCHEMA)
            raise ScenarioError(dotted, value, f"unknown key; [fleet] has: {known}")
        return section, key
    if section not in SCHEMA:
        known = ", ".join([*SECTIONS, "fleet", "robots.<index>"])
        raise ScenarioError(dotted, value, f"unknown section {section!r}; known: {known}")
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
        if dotted.startswith(MEMBER_PREFIX):
            set_member_key(merged, dotted, value)
            continue
        section, key = _split_key(dotted, value)
        if section == "fleet" and key in DIRECTION_KEYS:
            other = DIRECTION_KEYS[1 - DIRECTION_KEYS.index(key)]
            table = merged.setdefault("fleet", {})
            if isinstance(table, dict):
                table.pop(other, None)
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
        if dotted.startswith(MEMBER_PREFIX):
            out.add("robots")  # copied on write by set_member_key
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
    if dotted.startswith(MEMBER_PREFIX):
        set_member_key(merged, dotted, UNSET)
        return
    section, key = _split_key(dotted, UNSET)
    table = merged if section == "" else merged.get(section, {})
    if isinstance(table, dict):
        table.pop(key, None)


def set_member_key(merged: dict[str, Any], dotted: str, value: Any) -> None:
    """``robots.<i>.<key>`` (a member's name, seed or ``[robot]`` key), ``robots.<i>.<section>.
    <key>`` or ``robots.<i>.controller.params.<name>`` set (``UNSET``: removed) in member i.

    The ``robots`` array is copied first (a sweep's base is shared by its runs). Setting one form
    of the member's position or direction replaces its other form, as for ``[robot]``; a member
    that gives no position takes the base ``[robot]``'s, converted, so ``robots.1.range_m`` alone
    keeps its angle.
    """
    index, path = _member_path(dotted, value)
    robots = merged.get("robots")
    if not isinstance(robots, list):
        rule = ("the scenario has no [[robots]] (fleet.count generates its robots: set fleet.* "
                "keys)" if isinstance(merged.get("fleet"), dict) else "the scenario has no "
                "[[robots]]")
        raise ScenarioError(dotted, value, rule)
    if index >= len(robots):
        raise ScenarioError(f"robots.{index}", value, f"index out of range: the scenario has "
                            f"{len(robots)} robots, robots.0 .. robots.{len(robots) - 1}")
    robots = merged["robots"] = [copy.deepcopy(m) for m in robots]
    member = robots[index]
    if not isinstance(member, dict):
        raise ScenarioError(f"robots.{index}", member, "must be a table")
    if len(path) == 1:
        _set_member_robot_key(merged, member, path[0], value)
        return
    table = member.setdefault(path[0], {})
    if path[1] == "params" and path[0] == "controller" and len(path) > 2:
        table = table.setdefault("params", {}) if isinstance(table, dict) else table
        path = [path[0], ".".join(path[2:])]
    if not isinstance(table, dict):
        raise ScenarioError(f"robots.{index}.{path[0]}", table, "must be a table")
    _set(table, path[-1], value)


def _member_path(dotted: str, value: Any) -> tuple[int, list[str]]:
    """(index, the rest of the dotted key) of ``robots.<i>...``, its key checked."""
    parts = dotted.split(".")
    if len(parts) < 3 or not (parts[1].isascii() and parts[1].isdigit()):
        raise ScenarioError(dotted, value, "a robot's key is robots.<index>.<key> with the "
                            "index from 0, e.g. robots.1.range_m or robots.0.controller.law")
    index, path = int(parts[1]), parts[2:]
    where = f"robots.{index}.{path[0]}"
    if path[0] in SHARED_KEYS:
        raise ScenarioError(where, value, "is shared by every robot (one QTM system, one "
                            f"physics, one target): set {path[0]} at the top level")
    if path[0] not in MEMBER_KEYS or (len(path) > 1) != (path[0] in MEMBER_SECTIONS):
        raise ScenarioError(dotted, value, f"unknown key; a robot of [[robots]] has: "
                            f"{', '.join(MEMBER_KEYS)} (sections: <section>.<key>)")
    if len(path) == 2 and path[1] not in SCHEMA[path[0]]:
        known = ", ".join(SCHEMA[path[0]])
        raise ScenarioError(dotted, value, f"unknown key; [{path[0]}] has: {known}")
    if len(path) > 2 and path[:2] != ["controller", "params"]:
        raise ScenarioError(dotted, value, f"unknown key; [{path[0]}] has: "
                            f"{', '.join(SCHEMA[path[0]])}")
    return index, path


def _set_member_robot_key(merged: dict[str, Any], member: dict[str, Any], key: str,
                          value: Any) -> None:
    """A member's own key; a start key replaces the member's other form of the same thing."""
    for forms in (POSITION_FORMS, DIRECTION_FORMS):
        if not any(key in keys for keys in forms):
            continue
        if forms is POSITION_FORMS:
            _member_position(merged, member, 1 if key in POSITION_FORMS[1] else 0)
        else:
            for other in (k for keys in forms for k in keys if k != key):
                member.pop(other, None)
    _set(member, key, value)


def _member_position(merged: dict[str, Any], member: dict[str, Any], form: int) -> None:
    """The member's position (its own, else the base ``[robot]``'s) in form ``form`` (0: x/y,
    1: range/angle about H at t = 0), in ``member``; left as it is where a value is not a
    number (``validate`` names it)."""
    keys = [k for ks in POSITION_FORMS for k in ks]
    own = any(k in member for k in keys)
    base = merged.get("robot", {})
    source = member if own or not isinstance(base, dict) else base
    position = {k: source[k] for k in keys if k in source}
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in position.values()):
        return
    scratch = {"robot": position, "target": merged.get("target", {})}
    if not isinstance(scratch["target"], dict):
        return
    (_to_polar if form == 1 else _to_cartesian)(scratch)
    for k in keys:
        member.pop(k, None)
    member.update(scratch["robot"])


def _set(table: dict[str, Any], key: str, value: Any) -> None:
    if value is UNSET:
        table.pop(key, None)
    else:
        table[key] = value
