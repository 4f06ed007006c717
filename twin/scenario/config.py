"""A validated scenario as frozen dataclasses (SI units; the dataclasses hold radians)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from twin.control.bearing import wrap_bearing
from twin.control.circles import Circles
from twin.robot.mocap import MocapConfig
from twin.robot.ranging import RangingConfig
from twin.robot.robot_params import RobotModel
from twin.scenario.ablation import AblationConfig
from twin.scenario.expectations import Expectation
from twin.units import NS_PER_S

__all__ = ["MocapConfig", "RangingConfig", "RobotModel"]  # the sensors' and model's own configs


@dataclass(frozen=True)
class TargetConfig:
    """Hostile target H: its position at t = 0 in the world frame [m] and how it moves
    (``twin.scenario.target_motion``; the keys of the other motions are None)."""

    x_m: float
    y_m: float
    motion: str = "still"
    velocity_mps: tuple[float, float] | None = None
    waypoints: tuple[tuple[float, float, float], ...] | None = None
    speed_mps: float | None = None
    heading_deg: float | None = None
    turn_rate_max_radps: float | None = None
    turn_interval_s: float | None = None


@dataclass(frozen=True)
class RobotConfig:
    """Initial pose and forward speed; heading anticlockwise from +x [rad]."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_mps: float
    start_from_rest: bool


@dataclass(frozen=True)
class ControllerConfig:
    """Turn-rate law and its loop: rate [Hz], uniform jitter [s], watchdog [s].

    ``law``: "blf", "cao" or "package.module:attribute"; ``params``: the ``[controller.params]``
    table handed to a user's law (empty for the built-in laws).
    """

    law: str
    delta: float
    kappa: float
    direction: str
    rate_hz: float
    jitter_s: float
    stale_after_s: float
    bearing_source: str
    range_rate_clock: str
    params: Mapping[str, Any] = field(default_factory=dict, hash=False)
    barrier_floor: float | None = None
    """The BLF law's floor of (delta^2 - eta^2) as a fraction of delta^2 (``BLFParams``); None:
    the law's default."""

    @property
    def period_ns(self) -> int:
        return round(NS_PER_S / self.rate_hz)


@dataclass(frozen=True)
class LinkConfig:
    """Command link PC -> robot: latency [s]."""

    latency_s: float


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo time step [s]."""

    timestep_s: float

    @property
    def timestep_ns(self) -> int:
        return round(self.timestep_s * NS_PER_S)


@dataclass(frozen=True)
class LabConfig:
    """Lab interlocks: stop within geofence_margin_m of r_s, or beyond arena_radius_m of H [m]."""

    geofence_margin_m: float
    arena_radius_m: float


@dataclass(frozen=True)
class SummaryConfig:
    """How the summary judges convergence: final averaging window [s] and tolerances."""

    final_window_s: float
    converged_range_tol_m: float
    converged_bearing_tol_rad: float


@dataclass(frozen=True)
class EstimatorConfig:
    """The range-rate estimator (``twin.scenario.sensing`` fills the tuning, docs/estimators.md).

    kind: "euler_loop", "euler_stamp", "kalman", "alpha_beta" or "line_fit".
    noise_std_m: range noise the filter assumes [m]; accel_std_mps2: range-acceleration std of
    its constant-velocity model [m/s^2]; window_s: the line fit's window [s]; gate_sigma:
    innovation gate [std] (0: off); sample_rate_hz: readings per second it sees [Hz]. NaN where
    the kind does not use the value.
    """

    kind: str = "euler_loop"
    noise_std_m: float = math.nan
    accel_std_mps2: float = math.nan
    window_s: float = math.nan
    gate_sigma: float = math.nan
    sample_rate_hz: float = math.nan


@dataclass(frozen=True)
class FleetMember:
    """One robot of ``[[robots]]``: its name (MJCF prefix, QTM body, endpoint and entity name) and
    its own complete single-robot view of the run (``scenario``: the shared target, circles,
    duration, MoCap and physics, with this robot's start, law, estimator, robot_model, link,
    ranging and seed)."""

    name: str
    scenario: Scenario


@dataclass(frozen=True)
class FleetConfig:
    """Several robots circling one target (``[[robots]]`` and ``[fleet]``, docs/fleet.md).

    members: the robots in file order (>= 2). neighbour_ranges: a law's ``m.neighbours`` is
    filled (the shared measurement of docs/fleet.md); off, it is empty. contact_distance_m: the
    centre distance below which two robots count as touching [m] (two body radii by default).
    """

    members: tuple[FleetMember, ...]
    neighbour_ranges: bool = False
    contact_distance_m: float = 0.14

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.members)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``resolved`` is the TOML-ready dict with every default filled in."""

    name: str
    description: str
    duration_s: float
    seed: int
    target: TargetConfig
    robot: RobotConfig
    circles: Circles
    controller: ControllerConfig
    mocap: MocapConfig
    link: LinkConfig
    physics: PhysicsConfig
    lab: LabConfig
    summary: SummaryConfig
    expect: tuple[Expectation, ...]
    resolved: Mapping[str, Any] = field(repr=False, compare=False)
    source: str = ""
    ranging: RangingConfig = field(default_factory=RangingConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    robot_model: RobotModel = field(default_factory=RobotModel)
    ideal: bool = False
    """``ideal = true``: ideal sensing and ideal actuation (``twin.scenario.ideal``)."""
    ideal_replaced: tuple[tuple[str, Any, Any], ...] = ()
    """The scenario file's keys ``ideal = true`` replaced: (dotted key, the file's value, the
    ideal value) (``twin.scenario.ideal.file_keys_ideal_replaces``)."""
    ablation: AblationConfig = field(default_factory=AblationConfig)
    fleet: FleetConfig | None = None
    """Several robots (``[[robots]]``): each member's own view; None for one robot. With a fleet,
    ``robot``, ``controller``, ``estimator`` ... are the first member's (docs/fleet.md)."""
    target_seed: int | None = None
    """The seed of the shared streams (the random-walk target, its MoCap noise); None: ``seed``.
    A fleet member's scenario holds the fleet's top seed here, its own ``seed`` being the
    member's (docs/fleet.md "Seeds"), so ``target_path`` of any member is the fleet's."""

    @property
    def duration_ns(self) -> int:
        return round(self.duration_s * NS_PER_S)

    @property
    def initial_range_m(self) -> float:
        return math.hypot(self.robot.x_m - self.target.x_m, self.robot.y_m - self.target.y_m)

    @property
    def initial_los_rad(self) -> float:
        """Line-of-sight angle gamma from the robot to the target [rad]."""
        return math.atan2(self.target.y_m - self.robot.y_m, self.target.x_m - self.robot.x_m)

    @property
    def initial_bearing_rad(self) -> float:
        """True bearing theta0 = psi - gamma, wrapped to [0, 2 pi) [rad]."""
        return wrap_bearing(self.robot.heading_rad - self.initial_los_rad)

    def replace(self, changes: Mapping[str, Any] | None = None, /, **dotted: Any) -> Scenario:
        """A new scenario with dotted keys changed, validated as ``--set`` is.

        ``s.replace({"controller.kappa": 0.05})`` or ``s.replace(duration_s=40)``; a value of
        None removes the key (as ``--unset``); ``controller.law`` may be a function or class.
        Raises ``ScenarioError(key, value, rule)`` exactly as the command line does.
        """
        from twin.scenario.validate import replace_scenario

        return replace_scenario(self, {**(changes or {}), **dotted})
