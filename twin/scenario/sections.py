"""The scenario's sections checked one by one, and the checks across them (rates, start).

Every failure is ``ScenarioError(key, value, rule)``.
"""

from __future__ import annotations

import math
from typing import Any

from twin.control.circles import Circles
from twin.errors import AssumptionError, ScenarioError
from twin.robot.hardware import MAX_WHEEL_SPEED_MPS
from twin.scenario.config import (
    ControllerConfig,
    MocapConfig,
    PhysicsConfig,
    RobotConfig,
    TargetConfig,
)
from twin.scenario.fields import non_negative, one_form, positive
from twin.scenario.law_keys import check_law_keys
from twin.scenario.schema import DIRECTION_FORMS, POSITION_FORMS
from twin.units import NS_PER_S


def robot_config(robot: dict[str, Any], target: TargetConfig) -> RobotConfig:
    if one_form(robot, POSITION_FORMS, "position") == 0:
        x, y = robot["x_m"], robot["y_m"]
    else:
        non_negative("robot.range_m", robot["range_m"])
        angle = math.radians(robot["angle_deg"])
        x = target.x_m + robot["range_m"] * math.cos(angle)
        y = target.y_m + robot["range_m"] * math.sin(angle)
    if one_form(robot, DIRECTION_FORMS, "direction") == 1:
        heading = math.radians(robot["heading_deg"])
    else:
        los = math.atan2(target.y_m - y, target.x_m - x)
        heading = los + math.radians(robot["bearing_deg"])
    heading = math.atan2(math.sin(heading), math.cos(heading))
    speed = robot["speed_mps"]
    positive("robot.speed_mps", speed)
    if speed > MAX_WHEEL_SPEED_MPS:
        raise ScenarioError(
            "robot.speed_mps",
            speed,
            f"must not exceed the wheel limit {MAX_WHEEL_SPEED_MPS:.4f} m/s",
        )
    return RobotConfig(x, y, heading, speed, robot["start_from_rest"])


def circles_config(table: dict[str, Any]) -> Circles:
    for key in ("desired_m", "auxiliary_m", "safety_m"):
        positive(f"circles.{key}", table[key])
    circles = Circles(table["desired_m"], table["auxiliary_m"], table["safety_m"])
    try:
        circles.require_assumption_1()
    except AssumptionError as error:
        raise ScenarioError("circles", dict(table), str(error)) from None
    return circles


def controller_config(table: dict[str, Any]) -> ControllerConfig:
    check_law_keys(table)
    if table["direction"] not in ("cw", "ccw"):
        raise ScenarioError("controller.direction", table["direction"], 'must be "cw" or "ccw"')
    if table["bearing_source"] not in ("range_only", "true"):
        raise ScenarioError(
            "controller.bearing_source", table["bearing_source"], 'must be "range_only" or "true"'
        )
    if table["law"] in ("blf", "blf_robust", "blf_spaced"):
        for key in ("delta", "kappa"):
            if table[key] is None:
                raise ScenarioError(f"controller.{key}", None,
                                    f'is required when law = "{table["law"]}"')
            positive(f"controller.{key}", table[key])
    _check_barrier_floor(table["law"], table["barrier_floor"])
    positive("controller.rate_hz", table["rate_hz"])
    non_negative("controller.jitter_s", table["jitter_s"])
    period = 1.0 / table["rate_hz"]
    if table["jitter_s"] >= period / 2:
        raise ScenarioError(
            "controller.jitter_s",
            table["jitter_s"],
            f"must be below half the period ({period / 2:g} s)",
        )
    positive("controller.stale_after_s", table["stale_after_s"])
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
        params=table["params"],
        barrier_floor=table["barrier_floor"],
    )


def _check_barrier_floor(law: str, floor: float | None) -> None:
    """``controller.barrier_floor``: only for law = "blf", in (0, 1) (``BLFParams``)."""
    if floor is None:
        return
    if law != "blf":
        raise ScenarioError("controller.barrier_floor", floor,
                            f'is read only by law = "blf" (law is {law!r})')
    if not 0.0 < floor < 1.0:
        raise ScenarioError("controller.barrier_floor", floor, "must be in (0, 1)")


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
        if end > duration_s:
            raise ScenarioError(key, item, f"must end by duration_s = {duration_s:g} s")
        out.append((start, end))
    return tuple(out)


def mocap_config(table: dict[str, Any], duration_s: float) -> MocapConfig:
    positive("mocap.rate_hz", table["rate_hz"])
    for key in ("position_noise_m", "yaw_noise_deg", "z_noise_m", "tilt_noise_deg", "latency_s"):
        non_negative(f"mocap.{key}", table[key])
    if not 0 <= table["dropout_rate"] < 1:
        raise ScenarioError("mocap.dropout_rate", table["dropout_rate"], "must be in [0, 1)")
    positive("mocap.dropout_burst_s", table["dropout_burst_s"])
    return MocapConfig(
        rate_hz=table["rate_hz"],
        position_noise_m=table["position_noise_m"],
        yaw_noise_rad=math.radians(table["yaw_noise_deg"]),
        latency_s=table["latency_s"],
        dropout_rate=table["dropout_rate"],
        dropout_burst_s=table["dropout_burst_s"],
        blackouts_s=_blackouts(table["blackouts_s"], duration_s),
        z_noise_m=table["z_noise_m"],
        tilt_noise_rad=math.radians(table["tilt_noise_deg"]),
    )


def _divides(step_ns: int, rate_hz: float) -> bool:
    period = NS_PER_S / rate_hz
    return abs(period / step_ns - round(period / step_ns)) < 1e-9 and round(period) % step_ns == 0


def check_rates(c: ControllerConfig, m: MocapConfig, p: PhysicsConfig) -> None:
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


def check_start(robot: RobotConfig, target: TargetConfig, circles: Circles) -> None:
    r0 = math.hypot(robot.x_m - target.x_m, robot.y_m - target.y_m)
    if r0 <= circles.safety_m:
        raise ScenarioError(
            "robot",
            {"range_m": round(r0, 6)},
            f"starts inside the safety circle r_s = {circles.safety_m:g} m",
        )
