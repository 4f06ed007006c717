"""What a run is: its ``RunInfo`` (identity, geometry, law columns) and its ``RunResult``.

Shared by the offline loop (``twin.sim``) and the lab runner (``twin.lab``), which must not
load the simulator to describe its own run.
"""

from __future__ import annotations

import dataclasses
import uuid
from dataclasses import dataclass
from typing import Any

from twin.law.binding import law_columns
from twin.robot.hardware import BODY_RADIUS_M, MAX_WHEEL_SPEED_MPS
from twin.scenario import Scenario, scenario_to_dict
from twin.trace.columns import RunInfo, Trace


@dataclass
class RunResult:
    """A finished (or failed) run: the trace and the summary dict (``summary.json``)."""

    trace: Trace
    summary: dict[str, Any]


def run_geometry(scenario: Scenario) -> dict[str, Any]:
    c = scenario.circles
    return {
        "target_xy": [scenario.target.x_m, scenario.target.y_m],
        "desired_m": c.desired_m,
        "auxiliary_m": c.auxiliary_m,
        "safety_m": c.safety_m,
        "body_radius_m": BODY_RADIUS_M,
        "wheel_limit_mps": MAX_WHEEL_SPEED_MPS,
    }


def run_info(scenario: Scenario) -> RunInfo:
    return RunInfo(
        name=scenario.name,
        seed=scenario.seed,
        duration_s=scenario.duration_s,
        scenario=scenario_to_dict(scenario),
        geometry=run_geometry(scenario),
        recording_id=f"{scenario.name}-seed{scenario.seed}-{uuid.uuid4().hex[:8]}",
        law_columns=law_columns(scenario),
    )


def fleet_run_info(scenario: Scenario) -> RunInfo:
    """A fleet's ``RunInfo`` (docs/fleet.md): its resolved scenario, the shared geometry, the
    robot names and each robot's law columns (``law_columns`` itself empty)."""
    info = run_info(scenario)
    return dataclasses.replace(
        info, law_columns=(), robots=scenario.fleet.names,
        robot_law_columns={m.name: law_columns(m.scenario) for m in scenario.fleet.members})
