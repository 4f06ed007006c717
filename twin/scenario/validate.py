"""Raw scenario dict -> ``Scenario``: types, ranges, bounds and cross-checks, before any work.

Every failure is ``ScenarioError(key, value, rule)``. The per-section checks are in ``sections``,
the typed fields in ``fields``, the limits on time, memory and work in ``bounds``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twin.errors import LawError, ScenarioError
from twin.law.binding import bind_law
from twin.law.session import law_reference
from twin.robot.robot_params import RANGES as ROBOT_MODEL_RANGES
from twin.robot.robot_params import RobotModel
from twin.scenario.ablation import ablation_config
from twin.scenario.bounds import check_cost, check_limits, check_magnitudes
from twin.scenario.config import (
    LabConfig,
    LinkConfig,
    PhysicsConfig,
    Scenario,
    SummaryConfig,
    TargetConfig,
)
from twin.scenario.expectations import parse_expectations
from twin.scenario.fields import folder_name, non_negative, positive, section
from twin.scenario.fleet import is_fleet, validate_fleet
from twin.scenario.ideal import (
    IDEAL_KEY,
    IDEAL_KEYS,
    drop_keys,
    file_keys_ideal_replaces,
    is_ideal_value,
    with_ideal,
)
from twin.scenario.overrides import UNSET, apply_overrides, parse_overrides
from twin.scenario.schema import FLEET_KEYS, SCHEMA, SECTIONS
from twin.scenario.sections import (
    check_rates,
    check_start,
    circles_config,
    controller_config,
    mocap_config,
    robot_config,
)
from twin.scenario.sensing import ranging_and_estimator
from twin.scenario.target_motion import check_motion
from twin.scenario.toml_io import read_toml


def validate(raw: Mapping[str, Any], source: str = "") -> Scenario:
    """Check every key of a raw scenario dict and build the ``Scenario``."""
    for key in raw:
        if key not in SCHEMA[""] and key not in SCHEMA and key not in ("expect", *FLEET_KEYS):
            known = ", ".join([*SCHEMA[""], *SECTIONS, "expect", *FLEET_KEYS])
            raise ScenarioError(key, raw[key], f"unknown key; the top level has: {known}")
    if is_fleet(raw):
        return validate_fleet(raw, source, validate)  # each robot validated as one, below
    top = section(raw, "")
    if top["ideal"]:
        raw = with_ideal(raw)
    folder_name("name", top["name"])
    positive("duration_s", top["duration_s"])
    if not 0 <= top["seed"] < 2**63:
        raise ScenarioError("seed", top["seed"], "must be in [0, 2^63)")
    sections = {s: section(raw, s) for s in SECTIONS}
    check_limits(top, sections)
    check_magnitudes(sections)
    target = TargetConfig(**check_motion(sections["target"], top["duration_s"], ScenarioError))
    robot = robot_config(sections["robot"], target)
    circles = circles_config(sections["circles"])
    controller = controller_config(sections["controller"])
    mocap = mocap_config(sections["mocap"], top["duration_s"])
    ranging, estimator, controller = ranging_and_estimator(
        sections, controller, mocap, robot, circles
    )
    link = LinkConfig(**sections["link"])
    non_negative("link.latency_s", link.latency_s)
    physics = PhysicsConfig(**sections["physics"])
    positive("physics.timestep_s", physics.timestep_s)
    if physics.timestep_s > 0.02:
        raise ScenarioError("physics.timestep_s", physics.timestep_s, "must be <= 0.02 s")
    check_cost(top, sections)
    check_rates(controller, mocap, physics)
    robot_model = _robot_model(sections["robot_model"])
    check_start(robot, target, circles)
    lab = LabConfig(**sections["lab"])
    non_negative("lab.geofence_margin_m", lab.geofence_margin_m)
    if lab.arena_radius_m <= circles.desired_m:
        raise ScenarioError(
            "lab.arena_radius_m", lab.arena_radius_m, "must exceed circles.desired_m"
        )
    summary_table = sections["summary"]
    for key, value in summary_table.items():
        positive(f"summary.{key}", value)
    summary = SummaryConfig(
        summary_table["final_window_s"],
        summary_table["converged_range_tol_m"],
        math.radians(summary_table["converged_bearing_tol_deg"]),
    )
    ablation = ablation_config(sections["ablation"], top["duration_s"])
    expect = parse_expectations(raw.get("expect", {}))
    resolved = _resolved(top, sections, raw.get("expect", {}))
    scenario = Scenario(
        name=top["name"],
        description=top["description"],
        duration_s=top["duration_s"],
        seed=top["seed"],
        target=target,
        robot=robot,
        circles=circles,
        controller=controller,
        mocap=mocap,
        link=link,
        physics=physics,
        lab=lab,
        summary=summary,
        expect=expect,
        resolved=resolved,
        source=source,
        ranging=ranging,
        estimator=estimator,
        robot_model=robot_model,
        ideal=top["ideal"],
        ablation=ablation,
    )
    _try_law(scenario)
    return scenario


def _try_law(scenario: Scenario) -> None:
    """Build the law and ``reset()`` it once, so that params it rejects, or a constructor or
    ``reset()`` that raises (or exits), are exit 2 here, before any work."""
    law = bind_law(scenario)
    try:
        law.reset()
    except LawError as error:
        raise ScenarioError("controller.law", scenario.controller.law, error.rule) from None


def _robot_model(table: dict[str, Any]) -> RobotModel:
    for key, (low, high) in ROBOT_MODEL_RANGES.items():
        if not low <= table[key] <= high:
            raise ScenarioError(f"robot_model.{key}", table[key], f"must be in [{low:g}, {high:g}]")
    return RobotModel(**table)


def _resolved(top: dict, sections: dict[str, dict], expect: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = dict(top)
    if not out["ideal"]:
        del out["ideal"]  # absent as before the key existed
    for name, table in sections.items():
        out[name] = {k: v for k, v in table.items() if v is not None}
    if not out["controller"].get("params"):
        out["controller"].pop("params", None)  # the built-in laws: as before the interface
    if not out["ablation"]:
        out.pop("ablation")  # off: as before the section existed
    if expect:
        out["expect"] = copy.deepcopy(dict(expect))
    return out


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | Sequence[str] = ()) -> Scenario:
    """Read, override and validate a scenario file.

    Args:
        path: TOML scenario file.
        overrides: dotted-key overrides, as a mapping or as ``"key=value"`` strings (``--set``).
    """
    if not isinstance(overrides, Mapping):
        overrides = parse_overrides(list(overrides))
    file_raw = read_toml(path)
    raw = apply_overrides(file_raw, overrides)
    replaced: list[tuple[str, Any, Any]] = []
    if overrides.get(IDEAL_KEY) is True and file_raw.get(IDEAL_KEY) is not True:
        replaced = file_keys_ideal_replaces(file_raw, overrides)
        raw = drop_keys(raw, [dotted for dotted, _, _ in replaced])
    scenario = validate(raw, source=str(path))
    if replaced:
        scenario = dataclasses.replace(scenario, ideal_replaced=tuple(replaced))
    return scenario


MEMBER_LAW = re.compile(r"robots\.[0-9]+\.controller\.law")
"""A member's law key (``robots.0.controller.law``): a law object becomes its reference."""


def scenario_overrides(changes: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted-key changes from Python: None removes the key (``--unset``); a law object in
    ``controller.law`` becomes its reference (``twin.law.session``)."""
    out: dict[str, Any] = {}
    for key, value in changes.items():
        if not isinstance(key, str):
            raise ScenarioError(str(key), value, "a key must be a dotted string such as "
                                "'controller.kappa'")
        if value is None:
            out[key] = UNSET
        elif key == "controller.law" or MEMBER_LAW.fullmatch(key):
            out[key] = law_reference(value)
        else:
            out[key] = value
    return out


def replace_scenario(scenario: Scenario, changes: Mapping[str, Any]) -> Scenario:
    """``Scenario.replace``: the resolved scenario with ``changes`` applied, validated again."""
    resolved = copy.deepcopy(dict(scenario.resolved))
    overrides = scenario_overrides(changes)
    ideal = overrides.get(IDEAL_KEY, scenario.ideal)
    if (False if ideal is UNSET else ideal is True) != scenario.ideal:
        _drop_implied(resolved, overrides, scenario.ideal)
    return validate(apply_overrides(resolved, overrides), source=scenario.source)


RESOLVED_DEFAULTS = {"estimator.kind": "euler_loop"}
"""Defaults as ``resolved`` holds them, where they differ from the schema's (``sensing``)."""


def _drop_implied(resolved: dict[str, Any], overrides: Mapping[str, Any], was_ideal: bool) -> None:
    """``replace(ideal=...)`` that turns ``ideal`` on or off: the resolved keys of
    ``IDEAL_KEYS`` that the old state implied (the ideal values, or the schema's defaults) are
    removed, unless ``overrides`` sets them, so the new state fills them in; a value the user
    chose stays (and turning ``ideal`` on over it is the error ``with_ideal`` gives)."""
    for dotted in IDEAL_KEYS:
        section_name, _, key = dotted.rpartition(".")
        table = resolved.get(section_name, {})
        if dotted in overrides or key not in table:
            continue
        default = RESOLVED_DEFAULTS.get(dotted, SCHEMA[section_name][key][1])
        implied = is_ideal_value(dotted, table[key]) if was_ideal else table[key] == default
        if implied:
            del table[key]
