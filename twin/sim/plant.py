"""The robot side of the loop (MuJoCo physics, command link, simulated MoCap) on the simulation
clock; the offline loop and ``twin serve`` both drive it."""

from __future__ import annotations

import numpy as np

from twin.errors import SimulationDivergedError
from twin.robot.drive import CommandLink
from twin.robot.mocap import MocapFrame, MocapSensor
from twin.robot.physics import KheperaPhysics
from twin.robot.ranging import RadioRanging, RangeFeed
from twin.scenario import Scenario
from twin.scenario.streams import RunGenerators
from twin.scenario.target_motion import target_noise_rng, target_path, tracked
from twin.units import NS_PER_S


class Plant:
    """The robot side of the loop: MuJoCo physics, the command link and the simulated MoCap.

    A moving ``[target]`` is the MuJoCo target body moved along ``target_path(scenario)`` on
    the simulation clock (``KheperaPhysics.follow_target``), and the MoCap measures it.

    Args:
        scenario: the validated scenario.
        generators: random streams (the MoCap ones, and the radio's with ``[ranging]`` radio).
        capture: frame numbers to capture, ascending; ``None`` captures every frame.
        physics: an existing accessor to reuse (reset here), else a new one.
    """

    def __init__(
        self,
        scenario: Scenario,
        generators: RunGenerators,
        capture: np.ndarray | None = None,
        physics: KheperaPhysics | None = None,
    ) -> None:
        self.scenario = scenario
        self.target = target_path(scenario)
        """H(t), the one path every reader uses (``target_motion.target_path``)."""
        self.tracks_target = tracked(scenario)
        """Whether MoCap frames carry the target's measured position (a moving ``[target]``)."""
        self.physics = physics or KheperaPhysics(
            scenario.physics.timestep_s, robot_model=scenario.robot_model, ideal=scenario.ideal)
        if self.physics.ideal != scenario.ideal:
            raise ValueError(f"Plant: the physics given has ideal = {self.physics.ideal}, the "
                             f"scenario ideal = {scenario.ideal}")
        self.ideal = scenario.ideal
        """Ideal actuation (``ideal = true``): the offline loop applies the exact wheel speeds
        V -+ Omega d_w / 2 (``drive.exact_wheels``) on physics without clamp or torque limit."""
        self.step_ns = scenario.physics.timestep_ns
        c, r = scenario.circles, scenario.robot
        self.physics.follow_target(self.target if self.target.moving else None)
        self.physics.place_markers(
            self.target.position(0.0), c.desired_m, c.auxiliary_m, c.safety_m
        )
        self.physics.reset(r.x_m, r.y_m, r.heading_rad, 0.0 if r.start_from_rest else r.speed_mps)
        self.mocap = MocapSensor(
            scenario.mocap, scenario.duration_ns, generators.mocap_noise, generators.mocap_dropout,
            target_noise_rng(scenario.seed) if self.tracks_target else None,
        )
        self.ranging: RangeFeed | None = None
        """The radio's readings on their way to the controller (``ranging.source = "radio"``);
        the offline loop captures them (``closed_loop``)."""
        if scenario.ranging.radio:
            radio = RadioRanging(scenario.ranging, scenario.duration_ns, generators.ranging)
            self.ranging = RangeFeed(radio)
        self.link = CommandLink(round(scenario.link.latency_s * NS_PER_S), self.step_ns)
        if capture is None:
            capture = np.arange(self.mocap.frame_count, dtype=np.int64)
        self._capture_ns = (np.asarray(capture, dtype=np.int64) * self.mocap.period_ns).tolist()
        self._capture_frames = np.asarray(capture, dtype=np.int64).tolist()
        self._next_capture = 0
        self.frames: dict[int, MocapFrame] = {}
        self.now_ns = 0
        self.steps = 0
        if not r.start_from_rest:
            self.physics.set_wheel_speeds(r.speed_mps, r.speed_mps)

    @property
    def capture_frames(self) -> list[int]:
        """The frame numbers this plant captures, ascending (the loop's schedule lists them)."""
        return self._capture_frames

    def send_wheel_speeds(self, t_ns: int, left_mps: float, right_mps: float) -> int:
        """A wheel command sent at ``t_ns``; returns when it takes effect [ns]."""
        return self.link.send(t_ns, left_mps, right_mps)

    def _step_to(self, t_ns: int) -> None:
        n = (t_ns - self.now_ns) // self.step_ns
        if n > 0:
            try:
                self.physics.step(n)
            except SimulationDivergedError:
                self.now_ns += n * self.step_ns
                raise
            self.now_ns += n * self.step_ns
            self.steps += n

    def advance_to(self, t_ns: int) -> None:
        """Step physics to the last step boundary <= ``t_ns``, capturing frames and applying
        commands at their own instants on the way."""
        capture_ns, link = self._capture_ns, self.link
        while True:
            cap = capture_ns[self._next_capture] if self._next_capture < len(capture_ns) else None
            due = link.next_due_ns()
            event = min(x for x in (cap, due, t_ns + 1) if x is not None)
            if event > t_ns:
                break
            self._step_to(event)
            if due == event:
                _, left, right = link.pop()
                self.physics.set_wheel_speeds(left, right)
            if cap == event:
                n = self._capture_frames[self._next_capture]
                self._next_capture += 1
                self.frames[n] = self.measure(n)
        self._step_to(t_ns)

    def measure(self, n: int) -> MocapFrame:
        """MoCap frame n of the physics' state now: the robot's pose and, where the MoCap tracks
        the target, the target body's position."""
        physics = self.physics
        if self.tracks_target:
            return self.mocap.measure_with_target(n, *physics.pose(), *physics.target_position())
        return self.mocap.measure(n, *physics.pose())

    def advance_near(self, t_ns: int) -> None:
        """``advance_to`` the physics step nearest ``t_ns``, but never past the next frame's
        capture instant (``twin serve`` takes the true pose there)."""
        next_capture = (self.now_ns // self.mocap.period_ns + 1) * self.mocap.period_ns
        self.advance_to(min(t_ns + self.step_ns // 2, next_capture - 1))

    def take_frame(self, n: int) -> MocapFrame | None:
        """The captured frame n (removed from the buffer), or None for n < 0."""
        return self.frames.pop(n, None) if n >= 0 else None
