"""Fleet scenarios built by hand for the fleet lab tests (apart from the ``[[robots]]`` parse)."""

from __future__ import annotations

import dataclasses

from twin.paths import SCENARIOS_DIR
from twin.scenario import Scenario, load_scenario
from twin.scenario.config import FleetConfig, FleetMember

MULTI = SCENARIOS_DIR / "paper_multi_entry.toml"


def fleet_scenario(overrides: dict | None = None, names: tuple[str, str] = ("kha", "khb"),
                   moving: bool = True, b_overrides: dict | None = None) -> Scenario:
    """Two robots on ``paper_multi_entry``: the second starts on the far side of H, its own
    seed (``b_overrides`` on top); with ``moving`` the target drifts at constant velocity."""
    base_over = {"duration_s": 4.0, **(overrides or {})}
    if moving:
        base_over.update({"target.motion": "constant_velocity", "target.velocity_mps": [0.01, 0.0]})
    a = load_scenario(MULTI, base_over)
    b = load_scenario(MULTI, {**base_over, "robot.x_m": -a.robot.x_m, "robot.y_m": -a.robot.y_m,
                              "seed": a.seed + 1, **(b_overrides or {})})
    fleet = FleetConfig((FleetMember(names[0], a), FleetMember(names[1], b)))
    return dataclasses.replace(a, fleet=fleet)
