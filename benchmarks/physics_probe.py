"""Measure the Khepera IV model: circle accuracy, speed loss, wheel step response, stepping speed.

Usage: ``.venv/bin/python benchmarks/physics_probe.py [--timestep 0.002] [--json]``.
The figures quoted in models/khepera4/README.md come from this script.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from twin.robot.physics import KheperaPhysics

V_MPS, OMEGA_RADPS = 0.6, -0.6
CIRCLE_S, STRAIGHT_S, SETTLE_S = 60.0, 10.0, 2.0
BLOCK = 5


def fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Kasa least-squares circle: centre (a, b) [m] and radius [m]."""
    A = np.column_stack([2.0 * x, 2.0 * y, np.ones_like(x)])
    (a, b, c), *_ = np.linalg.lstsq(A, x**2 + y**2, rcond=None)
    return float(a), float(b), math.sqrt(c + a * a + b * b)


def circle_error_m(dt: float) -> float:
    """Fitted radius minus V/|Omega| [m] for wheel speeds V +- Omega d_w / 2 over 60 s."""
    p = KheperaPhysics(dt)
    half = 0.5 * OMEGA_RADPS * p.wheel_base_m
    p.reset(0.0, 0.0, 0.0, V_MPS)
    p.set_wheel_speeds(V_MPS - half, V_MPS + half)
    xy = []
    while p.time_s < CIRCLE_S:
        p.step(BLOCK)
        if p.time_s > SETTLE_S:
            xy.append(p.pose()[:2])
    x, y = np.array(xy).T
    return fit_circle(x, y)[2] - V_MPS / abs(OMEGA_RADPS)


def speed_loss(dt: float) -> float:
    """1 - (distance / time) / commanded speed on a straight line, after a start at speed."""
    p = KheperaPhysics(dt)
    p.reset(0.0, 0.0, 0.0, V_MPS)
    p.set_wheel_speeds(V_MPS, V_MPS)
    p.step(round(STRAIGHT_S / dt))
    x, y, _ = p.pose()
    return 1.0 - math.hypot(x, y) / p.time_s / V_MPS


def rise_95_s(dt: float, start_mps: float, end_mps: float) -> dict[str, float]:
    """Time [s] for the wheel rim speed and the body speed to cover 95 % of a step."""
    p = KheperaPhysics(dt)
    p.reset(0.0, 0.0, 0.0, start_mps)
    p.set_wheel_speeds(end_mps, end_mps)
    level = start_mps + 0.95 * (end_mps - start_mps)
    out: dict[str, float] = {}
    peak = start_mps
    while p.time_s < 1.0:
        p.step(1)
        wheel, body = p.wheel_speeds()[0], float(p.data.qvel[0])
        peak = max(peak, body)
        for key, value in (("wheel_s", wheel), ("body_s", body)):
            if key not in out and value >= level:
                out[key] = p.time_s
    out["body_overshoot_mps"] = peak - end_mps
    return out


def steps_per_second(dt: float, seconds: float = 3.0) -> float:
    """Physics steps per wall-clock second when stepping in step(5) blocks, robot turning."""
    p = KheperaPhysics(dt)
    p.reset(0.0, 0.0, 0.0, V_MPS)
    p.set_wheel_speeds(0.55, 0.65)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            p.step(BLOCK)
        steps += 100 * BLOCK
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timestep", type=float, default=0.002, help="physics time step [s]")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    dt = args.timestep
    result = {
        "timestep_s": dt,
        "circle_radius_error_m": circle_error_m(dt),
        "straight_speed_loss": speed_loss(dt),
        "step_0_to_0.6": rise_95_s(dt, 0.0, 0.6),
        "step_0.3_to_0.31": rise_95_s(dt, 0.3, 0.31),
        "steps_per_second_step5": steps_per_second(dt),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    for key, value in result.items():
        print(f"{key:28s} {value}")


if __name__ == "__main__":
    main()
