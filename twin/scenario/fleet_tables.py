"""The ``[fleet]`` table and the ``[[robots]]`` array checked, and the generator form's
members (docs/fleet.md "Scenario"). Every failure is ``ScenarioError(key, value, rule)``."""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping
from typing import Any

from twin.errors import ScenarioError
from twin.scenario.bounds import (
    FLEET_MAGNITUDES,
    MAX_ROBOT_NAME_CHARS,
    MAX_ROBOTS,
    check_magnitudes,
)
from twin.scenario.fields import positive, typed
from twin.scenario.schema import (
    FLEET_SCHEMA,
    GENERATOR_KEYS,
    MEMBER_KEYS,
    MEMBER_SECTIONS,
    SHARED_KEYS,
)

NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")
RESERVED_NAMES = ("target",)
"""Names a robot may not take: the moving target's QTM 6D body is ``target``."""
NOT_YET = "not yet with several robots ([[robots]] / [fleet]); run each robot on its own"


def fleet_table(raw: Mapping[str, Any]) -> dict[str, Any]:
    """``[fleet]`` typed, its defaults filled (None: absent), checked against ``[[robots]]``."""
    table = raw.get("fleet", {})
    if not isinstance(table, Mapping):
        raise ScenarioError("fleet", table, "must be a table")
    for key in table:
        if key not in FLEET_SCHEMA:
            raise ScenarioError(f"fleet.{key}", table[key],
                                f"unknown key; [fleet] has: {', '.join(FLEET_SCHEMA)}")
    out = {key: typed(f"fleet.{key}", table[key], kind) if key in table else default
           for key, (kind, default) in FLEET_SCHEMA.items()}
    check_magnitudes({"fleet": out}, ranges=FLEET_MAGNITUDES)
    positive("fleet.contact_distance_m", out["contact_distance_m"])
    if "robots" in raw:
        _no_generator_keys(out)
    else:
        _check_generator(out)
    return out


def _no_generator_keys(fleet: Mapping[str, Any]) -> None:
    for key in GENERATOR_KEYS:
        if fleet[key] is not None:
            rule = ("give either [[robots]] or fleet.count, not both" if key == "count" else
                    "belongs to the generator form (fleet.count); [[robots]] gives each robot's "
                    "start itself")
            raise ScenarioError(f"fleet.{key}", fleet[key], rule)


def _check_generator(fleet: dict[str, Any]) -> None:
    """The generator form: 2 <= count <= ``MAX_ROBOTS``, range_m given, one direction."""
    count = fleet["count"]
    if count is None:
        raise ScenarioError("fleet.count", None, "is required without [[robots]]: give "
                            "[[robots]] (two or more tables) or fleet.count")
    if count == 1:
        raise ScenarioError("fleet.count", 1, "one robot: drop [fleet] (and give its start in "
                            "[robot])")
    check_count("fleet.count", count, count)
    if fleet["range_m"] is None:
        raise ScenarioError("fleet.range_m", None, "is required with fleet.count: every "
                            "robot's start range about H [m]")
    if fleet["bearing_deg"] is not None and fleet["heading_deg"] is not None:
        shown = {"bearing_deg": fleet["bearing_deg"], "heading_deg": fleet["heading_deg"]}
        raise ScenarioError("fleet.direction", shown, "give at most one of bearing_deg or "
                            "heading_deg (default: bearing_deg = 90)")


def check_count(key: str, value: Any, count: int) -> None:
    if count < 2:
        raise ScenarioError(key, value, "a fleet needs at least 2 robots (one robot: drop "
                            "[[robots]] and [fleet], and give its start in [robot])")
    if count > MAX_ROBOTS:
        raise ScenarioError(key, value, f"at most {MAX_ROBOTS} robots: each adds its bodies, "
                            "contacts, controller loop and streams to the one Python loop, so "
                            "the run costs about N times one robot's")


def generated_tables(fleet: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``fleet.count`` robots ``khepera1`` ... on the circle of ``range_m`` about H(0): robot i
    at angle_deg + i x spacing_deg (wrapped to [-180, 180] deg), spacing 360 / count by
    default, every robot at ``bearing_deg`` (default 90) or ``heading_deg``."""
    count = fleet["count"]
    spacing = 360.0 / count if fleet["spacing_deg"] is None else fleet["spacing_deg"]
    start = fleet["angle_deg"] or 0.0
    if fleet["heading_deg"] is not None:
        direction = {"heading_deg": fleet["heading_deg"]}
    else:
        direction = {"bearing_deg": 90.0 if fleet["bearing_deg"] is None else fleet["bearing_deg"]}
    return [{"name": f"khepera{i + 1}", "range_m": fleet["range_m"],
             "angle_deg": math.remainder(start + i * spacing, 360.0), **direction}
            for i in range(count)]


def member_tables(robots: Any) -> list[dict[str, Any]]:
    """``[[robots]]`` checked: an array of 2 .. ``MAX_ROBOTS`` tables of known keys, each with
    a valid, unique name (copies, so the caller's raw is never changed)."""
    if not isinstance(robots, list) or not all(isinstance(m, Mapping) for m in robots):
        shown = robots if not isinstance(robots, list) else [type(m).__name__ for m in robots]
        raise ScenarioError("robots", shown, "must be an array of tables ([[robots]])")
    check_count("robots", len(robots), len(robots))
    seen: dict[str, int] = {}
    for i, member in enumerate(robots):
        _check_member_keys(i, member)
        name = check_name(i, member.get("name"))
        if name.casefold() in seen:
            raise ScenarioError(f"robots[{i}].name", name, f"is robots[{seen[name.casefold()]}]'s "
                                "name too; names must be unique (case-insensitive: they become "
                                "folder names)")
        seen[name.casefold()] = i
    return [copy.deepcopy(dict(m)) for m in robots]


def _check_member_keys(i: int, member: Mapping[str, Any]) -> None:
    for key, value in member.items():
        if key in SHARED_KEYS:
            raise ScenarioError(f"robots[{i}].{key}", value, "is shared by every robot (one QTM "
                                "system, one physics, one target): set it at the top level")
        if key == "ablation":
            raise ScenarioError(f"robots[{i}].{key}", value, NOT_YET)
        if key not in MEMBER_KEYS:
            raise ScenarioError(f"robots[{i}].{key}", value,
                                f"unknown key; a robot of [[robots]] has: {', '.join(MEMBER_KEYS)}")
        if key in MEMBER_SECTIONS and not isinstance(value, Mapping):
            raise ScenarioError(f"robots[{i}].{key}", value, "must be a table")


def check_name(i: int, name: Any) -> str:
    """A robot's name: a QTM 6D body, an MJCF prefix, a folder, an endpoint and entity name."""
    key = f"robots[{i}].name"
    if name is None:
        raise ScenarioError(key, None, "is required: the robot's QTM 6D body, MJCF prefix, "
                            "endpoint and folder name")
    if not isinstance(name, str):
        raise ScenarioError(key, name, "must be a string")
    if not NAME_PATTERN.fullmatch(name) or "__" in name:
        raise ScenarioError(key, name, 'must match [A-Za-z][A-Za-z0-9_-]* without "__" (a QTM '
                            'body, MJCF prefix, folder and entity path; "__" joins two names in '
                            "fleet.csv's columns)")
    if len(name) > MAX_ROBOT_NAME_CHARS:
        raise ScenarioError(key, name, f"must be at most {MAX_ROBOT_NAME_CHARS} characters")
    if name.casefold() in RESERVED_NAMES:
        raise ScenarioError(key, name, "is the moving target's QTM body name; choose another")
    return name
