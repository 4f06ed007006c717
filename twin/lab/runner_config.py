"""Where the lab runner connects and how careful it is (``RunnerConfig``)."""

from __future__ import annotations

from dataclasses import dataclass

from twin.errors import ScenarioError
from twin.lab import robot_protocol as rp
from twin.robot.hardware import MAX_SPEED_UNITS


@dataclass(frozen=True)
class RunnerConfig:
    """Where the lab runner connects and how careful it is.

    qtm_host, qtm_port: QTM RT server (little-endian port, 22223 by default).
    robot_host, robot_port: the robot's command server (docs/robot-protocol.md).
    body: rigid-body name of the robot in QTM's 6D settings.
    target_body: rigid-body name of the target in QTM's 6D settings (``lab.target_body``): each
      frame then carries the target's measured position, which the controller ranges to; None
      (the default): the scenario's fixed H.
    max_wheel_units: wheel clamp [speed units], at most 1200.
    robot_timeout_s: on-robot command timeout set at connect [s]; None: max(0.25, 5 T_c).
    preflight_timeout_s: how long to wait for the first valid frame of the body [s].
    connect_timeout_s: per-connection timeout, and per reply while connecting [s].
    reply_timeout_s: longest wait for the robot's reply to a wheel command in the loop [s].
    stream: ``StreamFrames`` rate selection sent to QTM.
    schedule: tick deadlines: ``"grid"`` (k T_c; the experiment) or ``"scenario"`` (the offline
      run's jittered ticks, so a dry-run reproduces the modelled loop; ``twin dryrun`` uses it).
    """

    qtm_host: str = "127.0.0.1"
    qtm_port: int = 22223
    robot_host: str = "127.0.0.1"
    robot_port: int = rp.DEFAULT_ROBOT_PORT
    body: str = "khepera"
    target_body: str | None = None
    max_wheel_units: int = MAX_SPEED_UNITS
    robot_timeout_s: float | None = None
    preflight_timeout_s: float = 5.0
    connect_timeout_s: float = 5.0
    reply_timeout_s: float = 1.0
    stream: str = "allframes"
    schedule: str = "grid"

    def __post_init__(self) -> None:
        if not 0 < self.max_wheel_units <= MAX_SPEED_UNITS:
            raise ScenarioError("lab.max_wheel_units", self.max_wheel_units,
                                f"must be in (0, {MAX_SPEED_UNITS}] speed units")
        if self.target_body is not None and (not self.target_body.strip()
                                             or self.target_body == self.body):
            raise ScenarioError("lab.target_body", self.target_body,
                                f"must be a non-empty body name other than lab.body "
                                f"({self.body!r})")
        if self.schedule not in ("grid", "scenario"):
            raise ScenarioError("lab.schedule", self.schedule, "must be 'grid' or 'scenario'")
