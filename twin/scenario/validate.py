"""Raw scenario dict -> ``Scenario``: types, ranges and cross-checks, before any work starts.

Every failure is ``ScenarioError(key, value, rule)``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twin.control.circles import Circles
from twin.errors import AssumptionError, ScenarioError
from twin.robot.hardware import MAX_WHEEL_SPEED_MPS
from twin.robot.robot_params import RANGES as ROBOT_MODEL_RANGES
from twin.robot.robot_params import RobotModel
from twin.scenario.config import (
    ControllerConfig,
    LabConfig,
    LinkConfig,
    MocapConfig,
    PhysicsConfig,
    RobotConfig,
    Scenario,
    SummaryConfig,
    TargetConfig,
)
from twin.scenario.expectations import parse_expectations
from twin.scenario.overrides import apply_overrides, parse_overrides
from twin.scenario.schema import DIRECTION_FORMS, POSITION_FORMS, REQUIRED, SCHEMA, SECTIONS
from twin.scenario.toml_io import read_toml
from twin.units import NS_PER_S


def _typed(dotted: str, value: Any, kind: type | tuple[type, ...]) -> Any:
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
        raise ScenarioError(dotted, value, f"must be a {kind.__name__}")
    return value


def _section(raw: Mapping[str, Any], section: str) -> dict[str, Any]:
    """Type-check one section and fill its defaults (``None`` = absent optional key)."""
    table = raw if section == "" else raw.get(section, {})
    if not isinstance(table, Mapping):
        raise ScenarioError(section, table, "must be a table")
    schema = SCHEMA[section]
    for key in table:
        if section == "" and key in SCHEMA and key != "":
            continue
        if section == "" and key == "expect":
            continue
        if key not in schema:
            dotted = f"{section}.{key}" if section else key
            where = f"[{section}]" if section else "the top level"
            raise ScenarioError(
                dotted, table[key], f"unknown key; {where} has: {', '.join(schema)}"
            )
    out: dict[str, Any] = {}
    for key, (kind, default) in schema.items():
        dotted = f"{section}.{key}" if section else key
        if key in table:
            out[key] = _typed(dotted, table[key], kind)
        elif default is REQUIRED:
            raise ScenarioError(dotted, None, "is required")
        else:
            out[key] = copy.deepcopy(default)
    return out


def _positive(dotted: str, value: float) -> None:
    if not value > 0:
        raise ScenarioError(dotted, value, "must be > 0")


def _non_negative(dotted: str, value: float) -> None:
    if value < 0:
        raise ScenarioError(dotted, value, "must be >= 0")


def _one_form(robot: dict[str, Any], forms: tuple[tuple[str, ...], ...], what: str) -> int:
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


def _robot(robot: dict[str, Any], target: TargetConfig) -> RobotConfig:
    if _one_form(robot, POSITION_FORMS, "position") == 0:
        x, y = robot["x_m"], robot["y_m"]
    else:
        _non_negative("robot.range_m", robot["range_m"])
        angle = math.radians(robot["angle_deg"])
        x = target.x_m + robot["range_m"] * math.cos(angle)
        y = target.y_m + robot["range_m"] * math.sin(angle)
    if _one_form(robot, DIRECTION_FORMS, "direction") == 1:
        heading = math.radians(robot["heading_deg"])
    else:
        los = math.atan2(target.y_m - y, target.x_m - x)
        heading = los + math.radians(robot["bearing_deg"])
    heading = math.atan2(math.sin(heading), math.cos(heading))
    speed = robot["speed_mps"]
    _positive("robot.speed_mps", speed)
    if speed > MAX_WHEEL_SPEED_MPS:
        raise ScenarioError(
            "robot.speed_mps",
            speed,
            f"must not exceed the wheel limit {MAX_WHEEL_SPEED_MPS:.4f} m/s",
        )
    return RobotConfig(x, y, heading, speed, robot["start_from_rest"])


def _circles(table: dict[str, Any]) -> Circles:
    for key in ("desired_m", "auxiliary_m", "safety_m"):
        _positive(f"circles.{key}", table[key])
    circles = Circles(table["desired_m"], table["auxiliary_m"], table["safety_m"])
    try:
        circles.require_assumption_1()
    except AssumptionError as error:
        raise ScenarioError("circles", dict(table), str(error)) from None
    return circles


def _controller(table: dict[str, Any]) -> ControllerConfig:
    if table["law"] not in ("blf", "cao"):
        raise ScenarioError("controller.law", table["law"], 'must be "blf" or "cao"')
    if table["direction"] not in ("cw", "ccw"):
        raise ScenarioError("controller.direction", table["direction"], 'must be "cw" or "ccw"')
    if table["bearing_source"] not in ("range_only", "true"):
        raise ScenarioError(
            "controller.bearing_source", table["bearing_source"], 'must be "range_only" or "true"'
        )
    if table["range_rate_clock"] not in ("loop", "frame"):
        raise ScenarioError(
            "controller.range_rate_clock", table["range_rate_clock"], 'must be "loop" or "frame"'
        )
    if table["law"] == "blf":
        for key in ("delta", "kappa"):
            if table[key] is None:
                raise ScenarioError(f"controller.{key}", None, 'is required when law = "blf"')
            _positive(f"controller.{key}", table[key])
    _positive("controller.rate_hz", table["rate_hz"])
    _non_negative("controller.jitter_s", table["jitter_s"])
    period = 1.0 / table["rate_hz"]
    if table["jitter_s"] >= period / 2:
        raise ScenarioError(
            "controller.jitter_s",
            table["jitter_s"],
            f"must be below half the period ({period / 2:g} s)",
        )
    _positive("controller.stale_after_s", table["stale_after_s"])
    return ControllerConfig(
        law=table["law"],
        delta=float(table["delta"] if table["delta"] is not None else math.nan),
        kappa=float(table["kappa"] if table["kappa"] is not None else math.nan),
        direction=table["direction"],
        rate_hz=table["rate_hz"],
        jitter_s=table["jitter_s"],
        stale_after_s=table["stale_after_s"],
        bearing_source=table["bearing_source"],
        range_rate_clock=table["range_rate_clock"],
    )


def _blackouts(value: list[Any], duration_s: float) -> tuple[tuple[float, float], ...]:
    out = []
    for i, item in enumerate(value):
        key = f"mocap.blackouts_s[{i}]"
        ok = isinstance(item, list) and len(item) == 2
        if not ok or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in item):
            raise ScenarioError(key, item, "must be a pair [start_s, end_s] of numbers")
        start, end = float(item[0]), float(item[1])
        if not 0 <= start < end:
            raise ScenarioError(key, item, "needs 0 <= start_s < end_s")
        out.append((start, end))
    return tuple(out)


def _mocap(table: dict[str, Any], duration_s: float) -> MocapConfig:
    _positive("mocap.rate_hz", table["rate_hz"])
    for key in ("position_noise_m", "yaw_noise_deg", "latency_s"):
        _non_negative(f"mocap.{key}", table[key])
    if not 0 <= table["dropout_rate"] < 1:
        raise ScenarioError("mocap.dropout_rate", table["dropout_rate"], "must be in [0, 1)")
    _positive("mocap.dropout_burst_s", table["dropout_burst_s"])
    return MocapConfig(
        rate_hz=table["rate_hz"],
        position_noise_m=table["position_noise_m"],
        yaw_noise_rad=math.radians(table["yaw_noise_deg"]),
        latency_s=table["latency_s"],
        dropout_rate=table["dropout_rate"],
        dropout_burst_s=table["dropout_burst_s"],
        blackouts_s=_blackouts(table["blackouts_s"], duration_s),
    )


def _robot_model(table: dict[str, Any]) -> RobotModel:
    for key, (low, high) in ROBOT_MODEL_RANGES.items():
        if not low <= table[key] <= high:
            raise ScenarioError(f"robot_model.{key}", table[key], f"must be in [{low:g}, {high:g}]")
    return RobotModel(**table)


def _divides(step_ns: int, rate_hz: float) -> bool:
    period = NS_PER_S / rate_hz
    return abs(period / step_ns - round(period / step_ns)) < 1e-9 and round(period) % step_ns == 0


def _check_rates(c: ControllerConfig, m: MocapConfig, p: PhysicsConfig) -> None:
    if c.rate_hz > m.rate_hz:
        raise ScenarioError(
            "controller.rate_hz", c.rate_hz, f"must not exceed mocap.rate_hz ({m.rate_hz:g} Hz)"
        )
    for dotted, rate in (("mocap.rate_hz", m.rate_hz), ("controller.rate_hz", c.rate_hz)):
        if not _divides(p.timestep_ns, rate):
            raise ScenarioError(
                "physics.timestep_s",
                p.timestep_s,
                f"must divide the period of {dotted} = {rate:g} Hz ({1 / rate:g} s) a whole number "
                "of times",
            )
    if c.stale_after_s <= 1.0 / m.rate_hz:
        raise ScenarioError(
            "controller.stale_after_s",
            c.stale_after_s,
            f"must exceed the MoCap period {1 / m.rate_hz:g} s",
        )


def _check_start(robot: RobotConfig, target: TargetConfig, circles: Circles) -> None:
    r0 = math.hypot(robot.x_m - target.x_m, robot.y_m - target.y_m)
    if r0 <= circles.safety_m:
        raise ScenarioError(
            "robot",
            {"range_m": round(r0, 6)},
            f"starts inside the safety circle r_s = {circles.safety_m:g} m",
        )


def validate(raw: Mapping[str, Any], source: str = "") -> Scenario:
    """Check every key of a raw scenario dict and build the ``Scenario``."""
    for key in raw:
        if key not in SCHEMA[""] and key not in SCHEMA and key != "expect":
            known = ", ".join([*SCHEMA[""], *SECTIONS, "expect"])
            raise ScenarioError(key, raw[key], f"unknown key; the top level has: {known}")
    top = _section(raw, "")
    if not top["name"].strip() or any(ch in top["name"] for ch in '/\\:*?"<>|'):
        raise ScenarioError("name", top["name"], "must be non-empty and usable as a folder name")
    _positive("duration_s", top["duration_s"])
    if not 0 <= top["seed"] < 2**63:
        raise ScenarioError("seed", top["seed"], "must be in [0, 2^63)")
    sections = {s: _section(raw, s) for s in SECTIONS}
    target = TargetConfig(**sections["target"])
    robot = _robot(sections["robot"], target)
    circles = _circles(sections["circles"])
    controller = _controller(sections["controller"])
    mocap = _mocap(sections["mocap"], top["duration_s"])
    link = LinkConfig(**sections["link"])
    _non_negative("link.latency_s", link.latency_s)
    physics = PhysicsConfig(**sections["physics"])
    _positive("physics.timestep_s", physics.timestep_s)
    if physics.timestep_s > 0.02:
        raise ScenarioError("physics.timestep_s", physics.timestep_s, "must be <= 0.02 s")
    _check_rates(controller, mocap, physics)
    robot_model = _robot_model(sections["robot_model"])
    _check_start(robot, target, circles)
    lab = LabConfig(**sections["lab"])
    _non_negative("lab.geofence_margin_m", lab.geofence_margin_m)
    if lab.arena_radius_m <= circles.desired_m:
        raise ScenarioError(
            "lab.arena_radius_m", lab.arena_radius_m, "must exceed circles.desired_m"
        )
    summary_table = sections["summary"]
    for key, value in summary_table.items():
        _positive(f"summary.{key}", value)
    summary = SummaryConfig(
        summary_table["final_window_s"],
        summary_table["converged_range_tol_m"],
        math.radians(summary_table["converged_bearing_tol_deg"]),
    )
    expect = parse_expectations(raw.get("expect", {}))
    resolved = _resolved(top, sections, raw.get("expect", {}))
    return Scenario(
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
        robot_model=robot_model,
    )


def _resolved(top: dict, sections: dict[str, dict], expect: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = dict(top)
    for name, table in sections.items():
        out[name] = {k: v for k, v in table.items() if v is not None}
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
    raw = apply_overrides(read_toml(path), overrides)
    return validate(raw, source=str(path))
