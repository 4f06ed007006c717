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
from twin.scenario.bounds import check_fleet_cost
from twin.scenario.config import FleetConfig, FleetMember, Scenario
from twin.scenario.fields import section
from twin.scenario.fleet_tables import (
    NOT_YET,
    fleet_table,
    generated_tables,
    member_tables,
)
from twin.scenario.schema import (
    DIRECTION_FORMS,
    FLEET_KEYS,
    MEMBER_SECTIONS,
    POSITION_FORMS,
    REQUIRED,
    SCHEMA,
)
from twin.scenario.streams import member_seed

SHARED_SECTIONS = ("target", "circles", "mocap", "physics", "lab", "summary")
ROBOT_KEYS = tuple(SCHEMA["robot"])
START_KEYS = tuple(k for forms in (POSITION_FORMS, DIRECTION_FORMS) for ks in forms for k in ks)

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
    members = [_member(base, table, i, top["seed"], generated, source, validate)
               for i, table in enumerate(tables)]
    first = members[0].scenario
    check_fleet_cost(first.duration_s, first.physics.timestep_s, [_rates(m) for m in members])
    spacing = None
    if generated:
        spacing = 360.0 / fleet["count"] if fleet["spacing_deg"] is None else fleet["spacing_deg"]
    check_contacts(members, fleet["contact_distance_m"], spacing)
    config = FleetConfig(tuple(members), fleet["neighbour_ranges"], fleet["contact_distance_m"])
    resolved = fleet_resolved(raw, first, top["seed"], fleet)
    return dataclasses.replace(first, seed=top["seed"], resolved=resolved, source=source,
                               fleet=config)


def _member(base: Mapping[str, Any], table: Mapping[str, Any], i: int, top_seed: int,
            generated: bool, source: str, validate: Validate) -> FleetMember:
    """Member ``i`` validated as one robot, its seed its own or derived (``member_seed``), the
    top seed as its ``target_seed`` (the shared streams)."""
    seed = table.get("seed", member_seed(top_seed, i))
    try:
        scenario = validate(member_raw(base, table, seed), source)
    except ScenarioError as error:
        raise renamed(error, i, generated) from None
    return FleetMember(table["name"], dataclasses.replace(scenario, target_seed=top_seed))


def _refuse_not_yet(raw: Mapping[str, Any]) -> None:
    """``ideal = true`` and an active ``[ablation]`` are one-robot features for now."""
    if raw.get("ideal") is True:
        raise ScenarioError("ideal", True, NOT_YET)
    ablation = raw.get("ablation")
    if isinstance(ablation, Mapping) and ablation.get("mode", "none") != "none":
        raise ScenarioError("ablation.mode", ablation.get("mode"), NOT_YET)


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
