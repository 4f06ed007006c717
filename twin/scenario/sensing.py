"""``[ranging]`` and ``[estimator]``: the range sensor, the range-rate estimator and its tuning.

Tuning rules (docs/estimators.md derives them), used where a key is not given:

    noise_std_m     sigma = ranging.noise_std_m (radio) or mocap.position_noise_m (MoCap),
                    at least NOISE_FLOOR_M
    accel_std_mps2  sigma_a = V^2 / r_d, the range acceleration of a robot passing the target
                    at the desired radius
    window_s        W = (72 sigma^2 / (f sigma_a^2))^(1/5), at least 3 / f: the window whose
                    slope noise 12 sigma^2 / (f W^3) and curvature lag (sigma_a W / 2)^2 add up
                    to the least (f = readings per second the estimator sees)
    gate_sigma      4: a reading whose innovation exceeds 4 innovation std is an outlier

``controller.range_rate_clock`` is the old name of the Euler kinds: "loop" means
``estimator.kind = "euler_loop"`` and "frame" means "euler_stamp"; given with a different
``estimator.kind`` it is refused.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from twin.control.circles import Circles
from twin.errors import ScenarioError
from twin.robot.ranging import SOURCES, RangingConfig
from twin.scenario.config import ControllerConfig, EstimatorConfig, MocapConfig, RobotConfig

KINDS = ("euler_loop", "euler_stamp", "kalman", "alpha_beta", "line_fit")
CLOCK_KINDS = {"loop": "euler_loop", "frame": "euler_stamp"}
NOISE_FLOOR_M = 1e-4
"""Smallest range noise a filter assumes [m]: a range is never exact, and sigma = 0 would make
the constant-velocity model's gains degenerate."""
DEFAULT_GATE_SIGMA = 4.0
MIN_WINDOW_READINGS = 3
"""Fewest readings a line-fit window must hold (the tuning rule's floor, 3 / f)."""
USES = {
    "kalman": ("noise_std_m", "accel_std_mps2", "gate_sigma"),
    "alpha_beta": ("noise_std_m", "accel_std_mps2", "gate_sigma"),
    "line_fit": ("noise_std_m", "accel_std_mps2", "window_s", "gate_sigma"),
}
"""The [estimator] tuning keys each kind uses; the Euler kinds use none."""
RADIO_KEYS = tuple(f.name for f in dataclasses.fields(RangingConfig) if f.name != "source")


def _quoted(names: tuple[str, ...] | list[str]) -> str:
    return " or ".join(f'"{n}"' for n in names)


def _ranging(table: dict[str, Any]) -> RangingConfig:
    source = table["source"]
    if source not in SOURCES:
        raise ScenarioError("ranging.source", source, f"must be {_quoted(SOURCES)}")
    if source == "mocap":
        for key in RADIO_KEYS:
            if table[key] is not None:
                raise ScenarioError(
                    f"ranging.{key}", table[key], 'applies only with ranging.source = "radio"'
                )
        return RangingConfig()
    defaults = RangingConfig()
    for key in RADIO_KEYS:
        if table[key] is None and key != "stale_after_s":
            table[key] = getattr(defaults, key)
    if table["stale_after_s"] is None and table["rate_hz"] > 0:
        table["stale_after_s"] = max(defaults.stale_after_s, 5.0 / table["rate_hz"])
    config = RangingConfig(**table)
    if not 0 < config.rate_hz <= 1000:
        raise ScenarioError("ranging.rate_hz", config.rate_hz, "must be in (0, 1000] Hz")
    if not 0 <= config.latency_s < 1:
        raise ScenarioError("ranging.latency_s", config.latency_s, "must be in [0, 1) s")
    if config.noise_std_m < 0:
        raise ScenarioError("ranging.noise_std_m", config.noise_std_m, "must be >= 0")
    if not -0.5 < config.scale_error < 0.5:
        raise ScenarioError("ranging.scale_error", config.scale_error, "must be in (-0.5, 0.5)")
    for key in ("outlier_probability", "loss_probability"):
        if not 0 <= getattr(config, key) < 1:
            raise ScenarioError(f"ranging.{key}", getattr(config, key), "must be in [0, 1)")
    if config.outlier_mean_m < 0:
        raise ScenarioError("ranging.outlier_mean_m", config.outlier_mean_m, "must be >= 0")
    if not config.stale_after_s > 1.0 / config.rate_hz:
        raise ScenarioError("ranging.stale_after_s", config.stale_after_s,
                            f"must be > the reading period 1 / rate_hz = {1 / config.rate_hz:g} s "
                            "(or the watchdog stops the robot between readings)")
    return config


def _kind(table: dict[str, Any], clock: str | None) -> str:
    if clock is not None and clock not in CLOCK_KINDS:
        raise ScenarioError(
            "controller.range_rate_clock",
            clock,
            'must be "loop" or "frame" (the old name of estimator.kind = "euler_loop" or '
            '"euler_stamp")',
        )
    kind = table["kind"]
    if kind is not None and kind not in KINDS:
        raise ScenarioError("estimator.kind", kind, f"must be {_quoted(KINDS)}")
    if clock is not None and kind is not None and CLOCK_KINDS[clock] != kind:
        raise ScenarioError(
            "controller.range_rate_clock",
            clock,
            f'conflicts with estimator.kind = "{kind}" (range_rate_clock is its old name: give '
            "estimator.kind alone)",
        )
    return kind or CLOCK_KINDS.get(clock or "loop", "euler_loop")


def _estimator(
    table: dict[str, Any],
    kind: str,
    ranging: RangingConfig,
    controller: ControllerConfig,
    mocap: MocapConfig,
    speed_mps: float,
    desired_m: float,
) -> EstimatorConfig:
    uses = USES.get(kind, ())
    for key in ("noise_std_m", "accel_std_mps2", "window_s", "gate_sigma"):
        value = table[key]
        if value is None:
            continue
        if key not in uses:
            users = [k for k, keys in USES.items() if key in keys]
            raise ScenarioError(f"estimator.{key}", value, f"is used only by kind {_quoted(users)}")
        if key == "gate_sigma" and value < 0:
            raise ScenarioError("estimator.gate_sigma", value, "must be >= 0 (0: no gate)")
        if key != "gate_sigma" and not value > 0:
            raise ScenarioError(f"estimator.{key}", value, "must be > 0")
    rate = ranging.rate_hz if ranging.radio else min(mocap.rate_hz, controller.rate_hz)
    if not uses:
        return EstimatorConfig(kind=kind, sample_rate_hz=rate)
    sensor_noise = ranging.noise_std_m if ranging.radio else mocap.position_noise_m
    noise = table["noise_std_m"] or max(sensor_noise, NOISE_FLOOR_M)
    accel = table["accel_std_mps2"] or speed_mps**2 / desired_m
    window = math.nan
    if "window_s" in uses:
        window = table["window_s"] or max((72 * noise**2 / (rate * accel**2)) ** 0.2, 3 / rate)
        if window < MIN_WINDOW_READINGS / rate:
            raise ScenarioError("estimator.window_s", window, f"must be >= {MIN_WINDOW_READINGS}"
                                f" / f = {MIN_WINDOW_READINGS / rate:g} s (a line fit needs at "
                                f"least {MIN_WINDOW_READINGS} readings; f = {rate:g} Hz)")
    gate = DEFAULT_GATE_SIGMA if table["gate_sigma"] is None else table["gate_sigma"]
    filled = {"noise_std_m": noise, "accel_std_mps2": accel, "window_s": window, "gate_sigma": gate}
    for key in uses:
        table[key] = filled[key]
    return EstimatorConfig(kind, noise, accel, window, gate, rate)


def ranging_and_estimator(
    sections: dict[str, dict[str, Any]],
    controller: ControllerConfig,
    mocap: MocapConfig,
    robot: RobotConfig,
    circles: Circles,
) -> tuple[RangingConfig, EstimatorConfig, ControllerConfig]:
    """Validate ``[ranging]`` and ``[estimator]``, fill their resolved tables in ``sections``
    (the tuning the run uses; ``controller.range_rate_clock`` folded into ``estimator.kind``)
    and return them with the controller config whose ``range_rate_clock`` matches the kind."""
    clock = sections["controller"]["range_rate_clock"]
    kind = _kind(sections["estimator"], clock)
    ranging = _ranging(sections["ranging"])
    estimator = _estimator(
        sections["estimator"], kind, ranging, controller, mocap, robot.speed_mps, circles.desired_m
    )
    sections["estimator"]["kind"] = kind
    sections["controller"]["range_rate_clock"] = None
    clock = "frame" if kind == "euler_stamp" else "loop"
    return ranging, estimator, dataclasses.replace(controller, range_rate_clock=clock)
