"""Several robots circling one target (``[[robots]]``, ``[fleet]``; docs/fleet.md "Scenario").

Each member becomes a complete one-robot raw scenario (``member_raw``): the base (the file less
``robots`` and ``fleet``) with the member's ``[robot]`` keys (its position or direction form
replaces the base's form), its seed, and its ``[robots.controller]``, ``[robots.estimator]``,
``[robots.robot_model]``, ``[robots.ranging]`` and ``[robots.link]`` keys merged in key by key.
That raw is checked by the one-robot ``validate``, so every rule applies; its error comes back
with the key prefixed ``robots[i].`` (a ``[robot]`` key without its section: ``robots[1].range_m``)
when the key is the robot's own, unchanged when it is shared (``physics.timestep_s``). In the
generator form (``fleet.count``) the start keys the generator sets are named ``fleet.<key>``.

Every failure is ``ScenarioError(key, value, rule)``, before any work.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from twin.errors import ScenarioError
from twin.scenario.bounds import (
    FLEET_MAGNITUDES,
    MAX_ROBOT_NAME_CHARS,
    MAX_ROBOTS,
    check_fleet_cost,
    check_magnitudes,
)
from twin.scenario.config import FleetConfig, FleetMember, Scenario
from twin.scenario.fields import positive, section, typed
from twin.scenario.schema import (
    DIRECTION_FORMS,
    FLEET_KEYS,
    FLEET_SCHEMA,
    GENERATOR_KEYS,
    MEMBER_KEYS,
    MEMBER_SECTIONS,
    POSITION_FORMS,
    REQUIRED,
    SCHEMA,
    SHARED_KEYS,
)
from twin.scenario.streams import member_seed

NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")
RESERVED_NAMES = ("target",)
"""Names a robot may not take: the moving target's QTM 6D body is ``target``."""
SHARED_SECTIONS = ("target", "circles", "mocap", "physics", "lab", "summary")
ROBOT_KEYS = tuple(SCHEMA["robot"])
START_KEYS = tuple(k for forms in (POSITION_FORMS, DIRECTION_FORMS) for ks in forms for k in ks)
NOT_YET = "not yet with several robots ([[robots]] / [fleet]); run each robot on its own"

Validate = Callable[[Mapping[str, Any], str], Scenario]


def is_fleet(raw: Mapping[str, Any]) -> bool:
    """Whether a raw scenario describes several robots (``robots`` or ``fleet`` at the top)."""
    return any(key in raw for key in FLEET_KEYS)


def validate_fleet(raw: Mapping[str, Any], source: str, validate: Validate) -> Scenario:
    """The fleet ``Scenario``: the first member's robot, controller, ... in the top-level fields,
    the top ``seed`` (the shared streams), ``fleet`` the members, ``resolved`` the whole file."""
    _refuse_not_yet(raw)
    fleet = fleet_table(raw)
    base = {k: v for k, v in raw.items() if k not in FLEET_KEYS}
    top = section(base, "")
    if not 0 <= top["seed"] < 2**63:
        raise ScenarioError("seed", top["seed"], "must be in [0, 2^63)")
    generated = fleet["count"] is not None
    tables = generated_tables(fleet) if generated else member_tables(raw["robots"])
    members = []
    for i, table in enumerate(tables):
        seed = table.get("seed", member_seed(top["seed"], i))
        try:
            scenario = validate(member_raw(base, table, seed), source)
        except ScenarioError as error:
            raise renamed(error, i, generated) from None
        scenario = dataclasses.replace(scenario, target_seed=top["seed"])  # the shared streams
        members.append(FleetMember(table["name"], scenario))
    first = members[0].scenario
    check_fleet_cost(first.duration_s, first.physics.timestep_s, [_rates(m) for m in members])
    spacing = None if not generated else fleet["spacing_deg"] or 360.0 / fleet["count"]
    check_contacts(members, fleet["contact_distance_m"], spacing)
    config = FleetConfig(tuple(members), fleet["neighbour_ranges"], fleet["contact_distance_m"])
    resolved = fleet_resolved(raw, first, top["seed"], fleet)
    return dataclasses.replace(first, seed=top["seed"], resolved=resolved, source=source,
                               fleet=config)


def _refuse_not_yet(raw: Mapping[str, Any]) -> None:
    """``ideal = true`` and an active ``[ablation]`` are one-robot features for now."""
    if raw.get("ideal") is True:
        raise ScenarioError("ideal", True, NOT_YET)
    ablation = raw.get("ablation")
    if isinstance(ablation, Mapping) and ablation.get("mode", "none") != "none":
        raise ScenarioError("ablation.mode", ablation.get("mode"), NOT_YET)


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
    _check_count("fleet.count", count, count)
    if fleet["range_m"] is None:
        raise ScenarioError("fleet.range_m", None, "is required with fleet.count: every "
                            "robot's start range about H [m]")
    if fleet["bearing_deg"] is not None and fleet["heading_deg"] is not None:
        shown = {"bearing_deg": fleet["bearing_deg"], "heading_deg": fleet["heading_deg"]}
        raise ScenarioError("fleet.direction", shown, "give at most one of bearing_deg or "
                            "heading_deg (default: bearing_deg = 90)")


def _check_count(key: str, value: Any, count: int) -> None:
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
    _check_count("robots", len(robots), len(robots))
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


def member_raw(base: Mapping[str, Any], table: Mapping[str, Any], seed: Any) -> dict[str, Any]:
    """Member ``table``'s complete one-robot raw scenario over ``base`` (a new dict)."""
    raw = copy.deepcopy(dict(base))
    robot = raw.get("robot", {})
    if isinstance(robot, Mapping):
        robot = dict(robot)
        for forms in (POSITION_FORMS, DIRECTION_FORMS):
            if any(key in table for keys in forms for key in keys):
                for key in (k for keys in forms for k in keys):
                    robot.pop(key, None)  # the member's form replaces the base's
        robot.update({k: copy.deepcopy(v) for k, v in table.items() if k in ROBOT_KEYS})
        raw["robot"] = robot
    for name in MEMBER_SECTIONS:
        if name in table:
            raw[name] = _merged(raw.get(name, {}), table[name])
    raw["seed"] = seed
    return raw


def _merged(base: Any, own: Mapping[str, Any]) -> Any:
    """``own`` over ``base`` key by key (``params`` too); a base that is not a table is left for
    ``validate`` to refuse."""
    if not isinstance(base, Mapping):
        return base
    out = dict(base)
    for key, value in own.items():
        if key == "params" and isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = {**out[key], **copy.deepcopy(dict(value))}
        else:
            out[key] = copy.deepcopy(value)
    return out


def renamed(error: ScenarioError, i: int, generated: bool) -> ScenarioError:
    """A member's error with its key as the user wrote it (module docstring); same value and
    rule, same class (a ``BudgetError`` stays one)."""
    key = member_key(error.key, i, generated)
    return error if key == error.key else type(error)(key, error.value, error.rule)


def member_key(key: str, i: int, generated: bool) -> str:
    """Where a member's error key lives in the fleet file (module docstring)."""
    head = re.split(r"[.\[]", key, maxsplit=1)[0]
    if generated:
        if key == "robot":
            return "fleet.range_m"  # the start: inside the safety circle
        sub = key.partition(".")[2]
        return f"fleet.{sub}" if head == "robot" and sub in START_KEYS else key
    if key == "robot":
        return f"robots[{i}]"
    if head == "robot":
        return f"robots[{i}].{key.partition('.')[2]}"
    if head in ("seed", *MEMBER_SECTIONS):
        return f"robots[{i}].{key}"
    return key


def _rates(member: FleetMember) -> tuple[float, float, float]:
    s = member.scenario
    radio = s.ranging.rate_hz if s.ranging.source == "radio" else 0.0
    return s.mocap.rate_hz, radio, s.controller.rate_hz


def check_contacts(members: Sequence[FleetMember], contact_m: float,
                   spacing_deg: float | None) -> None:
    """No two robots start with their centres closer than ``contact_m`` [m]; ``spacing_deg``:
    the generator's spacing [deg] (the key an error names), None for ``[[robots]]``."""
    for j, later in enumerate(members):
        for i, earlier in enumerate(members[:j]):
            a, b = earlier.scenario.robot, later.scenario.robot
            distance = math.hypot(a.x_m - b.x_m, a.y_m - b.y_m)
            if distance >= contact_m:
                continue
            where = f"closer than fleet.contact_distance_m = {contact_m:g} m (centre distance)"
            if spacing_deg is not None:
                raise ScenarioError("fleet.spacing_deg", spacing_deg, f"{earlier.name} and "
                                    f"{later.name} would start {distance:.4g} m apart, {where}: "
                                    "widen fleet.spacing_deg or fleet.range_m")
            raise ScenarioError(f"robots[{j}]", {"name": later.name, "distance_m":
                                round(distance, 6)}, f"starts {distance:.4g} m from "
                                f"robots[{i}] ({earlier.name!r}), {where}")


def fleet_resolved(raw: Mapping[str, Any], first: Scenario, seed: int,
                   fleet: Mapping[str, Any]) -> dict[str, Any]:
    """The whole fleet as a TOML-ready dict that loads back to the same scenario: the top keys
    and shared sections as resolved, the base's per-robot sections as given with the schema's
    defaults filled (what every member starts from), ``[[robots]]`` as given (a member's seed
    only if it gave one: the others stay derived, so ``replace(seed=...)`` moves them),
    ``[fleet]`` with its defaults (absent optional keys omitted, so
    ``replace({"fleet.count": 4})`` re-derives the spacing)."""
    done = first.resolved
    out: dict[str, Any] = {key: copy.deepcopy(done[key]) for key in ("name", "description",
                                                                       "duration_s")}
    out["seed"] = seed
    for name in SHARED_SECTIONS:
        out[name] = copy.deepcopy(done[name])
    for name in ("robot", *MEMBER_SECTIONS):
        out[name] = _with_defaults(name, raw.get(name, {}))
    if "expect" in done:
        out["expect"] = copy.deepcopy(done["expect"])
    out["fleet"] = {k: v for k, v in fleet.items() if v is not None}
    if "robots" in raw:
        out["robots"] = copy.deepcopy(raw["robots"])
    return out


def _with_defaults(name: str, table: Mapping[str, Any]) -> dict[str, Any]:
    """A base per-robot section as given, with the schema's plain defaults added (not the
    derived ones, which depend on each member: ``estimator.kind``, the radio's tuning)."""
    out = copy.deepcopy(dict(table))
    for key, (_, default) in SCHEMA[name].items():
        if key not in out and default is not None and default is not REQUIRED and default != {}:
            out[key] = copy.deepcopy(default)
    return out
