"""Fleet scenarios built by hand for the fleet lab tests, and - until ``twin.sim.fleet_plant``
is on this branch - a stand-in of its ``FleetPlant`` API made of one real ``Plant`` per robot
(real MuJoCo each; no robot-robot contacts). ``install_fleet_plant`` puts it in place only when
the real module is missing, and says so."""

from __future__ import annotations

import dataclasses
import importlib
import sys
import types
from typing import NamedTuple

from twin.paths import SCENARIOS_DIR
from twin.robot.mocap import MocapFrame
from twin.scenario import Scenario, load_scenario
from twin.scenario.config import FleetConfig, FleetMember
from twin.scenario.streams import RunGenerators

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


class FleetFrame(NamedTuple):
    bodies: tuple[MocapFrame, ...]
    target_x_m: float
    target_y_m: float


class _Robots:
    def __init__(self, plants) -> None:
        self._plants = plants

    def robot(self, i):
        return self._plants[i].physics


class IndependentPlants:
    """The ``FleetPlant`` API over one ``Plant`` per member (see the module docstring)."""

    def __init__(self, scenario: Scenario) -> None:
        from twin.sim.plant import Plant

        members = scenario.fleet.members
        self.names = tuple(m.name for m in members)
        self.plants = [Plant(m.scenario, RunGenerators.from_seed(m.scenario.seed))
                       for m in members]
        self.physics = _Robots(self.plants)
        self.target = self.plants[0].target
        self.tracks_target = self.plants[0].tracks_target
        self.mocap_period_ns = self.plants[0].mocap.period_ns
        self.mocap_latency_ns = self.plants[0].mocap.latency_ns

    @property
    def now_ns(self) -> int:
        return self.plants[0].now_ns

    def send_wheel_speeds(self, i, t_ns, left, right):
        return self.plants[i].send_wheel_speeds(t_ns, left, right)

    def advance_to(self, t_ns):
        for p in self.plants:
            p.advance_to(t_ns)

    def advance_near(self, t_ns):
        for p in self.plants:
            p.advance_near(t_ns)

    def take_frame(self, n):
        frames = [p.take_frame(n) for p in self.plants]
        if frames[0] is None:
            return None
        return FleetFrame(tuple(frames), frames[0].target_x_m, frames[0].target_y_m)

    def true_poses(self):
        return tuple(p.physics.pose() for p in self.plants)


def install_fleet_plant() -> bool:
    """True when the real ``twin.sim.fleet_plant`` is importable; else install the stand-in."""
    try:
        importlib.import_module("twin.sim.fleet_plant")
        return True
    except ImportError:
        module = types.ModuleType("twin.sim.fleet_plant")  # what twin.sim.fleet imports, too
        module.FleetPlant = IndependentPlants
        module.FleetFrame = FleetFrame
        module.member_generators = lambda m: RunGenerators.from_seed(m.scenario.seed)
        module.pair_distances = None
        sys.modules["twin.sim.fleet_plant"] = module
        return False
