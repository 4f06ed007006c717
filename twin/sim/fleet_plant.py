"""The robot side of a fleet's loop: one MuJoCo scene with every robot, each robot's command link
and radio, and one MoCap system capturing every body at once (docs/fleet.md).

One QTM system: frame n of every body is captured at n T_m and arrives ``mocap.latency_s`` later
(the shared ``[mocap]``); each body has its own noise and occlusion streams (its member's seed),
so a robot's frames are those its single-robot run would draw from the same seed. A moving
target is measured once per frame (the shared target stream) and every robot's frame carries
that measurement.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from twin.robot.drive import CommandLink
from twin.robot.mocap import MocapFrame, MocapSensor
from twin.robot.physics import FleetPhysics, RobotBody
from twin.robot.ranging import RadioRanging, RangeFeed
from twin.scenario import FleetMember, Scenario
from twin.scenario.streams import RunGenerators
from twin.scenario.target_motion import target_noise_rng, target_path, tracked
from twin.units import NS_PER_S

Pose = tuple[float, float, float]


class FleetFrame(NamedTuple):
    """MoCap frame n of every body: ``bodies`` in robot order (each its own noise and
    occlusion), the target's measured position (NaN where the MoCap does not track it), and the
    true poses at the capture instant (ground truth, for the pair distances)."""

    frame_number: int
    capture_ns: int
    bodies: tuple[MocapFrame, ...]
    target_x_m: float
    target_y_m: float
    true_poses: tuple[Pose, ...]


@dataclass
class RobotSide:
    """One robot's part of the plant: its body in the scene, its MoCap streams, command link and
    radio (``ranging.source = "radio"``)."""

    member: FleetMember
    body: RobotBody
    mocap: MocapSensor
    link: CommandLink
    ranging: RangeFeed | None
    radio_times_ns: list[int]
    next_radio: int = 0


def member_generators(member: FleetMember) -> RunGenerators:
    """A robot's random streams: those of a single-robot run with its seed."""
    return RunGenerators.from_seed(member.scenario.seed)


class FleetPlant:
    """Every robot's physics, command link, MoCap body and radio on one simulation clock.

    Args:
        scenario: a validated fleet scenario (``scenario.fleet`` set).
        physics: an existing ``FleetPhysics`` of the same robots to reuse (reset here).
        radio_until_ns: radio readings are captured up to this instant [ns] (the offline loop
            passes its last tick + 1; default the run's duration).
    """

    def __init__(self, scenario: Scenario, physics: FleetPhysics | None = None,
                 radio_until_ns: int | None = None) -> None:
        if scenario.fleet is None:
            raise ValueError("FleetPlant: the scenario has one robot (no [[robots]])")
        self.scenario = scenario
        fleet = scenario.fleet
        self.names = fleet.names
        self.target = target_path(scenario)
        self.tracks_target = tracked(scenario)
        self.step_ns = scenario.physics.timestep_ns
        self.physics = physics or FleetPhysics(
            scenario.physics.timestep_s, self.names,
            [m.scenario.robot_model for m in fleet.members])
        c = scenario.circles
        self.physics.follow_target(self.target if self.target.moving else None)
        self.physics.place_markers(self.target.position(0.0), c.desired_m, c.auxiliary_m,
                                   c.safety_m)
        self.physics.reset([_start(m.scenario) for m in fleet.members])
        until = scenario.duration_ns if radio_until_ns is None else radio_until_ns
        self.robots = tuple(self._side(i, m, until) for i, m in enumerate(fleet.members))
        self.mocap_period_ns = scenario.mocap.period_ns
        self.mocap_latency_ns = round(scenario.mocap.latency_s * NS_PER_S)
        self.frame_count = self.robots[0].mocap.frame_count
        self._target_noise = (
            target_noise_rng(scenario.seed).standard_normal((self.frame_count, 2))
            * scenario.mocap.position_noise_m).tolist() if self.tracks_target else None
        self._radio_heap = [(s.radio_times_ns[0], i) for i, s in enumerate(self.robots)
                            if s.radio_times_ns]
        heapq.heapify(self._radio_heap)
        self._next_frame = 0
        self.frames: dict[int, FleetFrame] = {}
        self.now_ns = 0
        self.steps = 0
        self.contacts: list[tuple[int, int, int]] = []
        """(t_ns, i, j) at every MoCap capture where robots i < j have a MuJoCo contact."""

    def _side(self, i: int, member: FleetMember, until_ns: int) -> RobotSide:
        s = member.scenario
        generators = member_generators(member)
        body = self.physics.robot(i)
        mocap = MocapSensor(s.mocap, s.duration_ns, generators.mocap_noise,
                            generators.mocap_dropout)
        feed, times = None, []
        if s.ranging.radio:
            feed = RangeFeed(RadioRanging(s.ranging, s.duration_ns, generators.ranging))
            times = feed.sensor.capture_times_ns(until_ns).tolist()
        link = CommandLink(round(s.link.latency_s * NS_PER_S), self.step_ns)
        if not s.robot.start_from_rest:
            body.set_wheel_speeds(s.robot.speed_mps, s.robot.speed_mps)
        return RobotSide(member, body, mocap, link, feed, times)

    def send_wheel_speeds(self, i: int, t_ns: int, left_mps: float, right_mps: float) -> int:
        """Robot i's wheel command sent at ``t_ns``; returns when it takes effect [ns]."""
        return self.robots[i].link.send(t_ns, left_mps, right_mps)

    def true_poses(self) -> tuple[Pose, ...]:
        """Every robot's true (x [m], y [m], yaw [rad]) now."""
        return tuple(side.body.pose() for side in self.robots)

    def _step_to(self, t_ns: int) -> None:
        n = (t_ns - self.now_ns) // self.step_ns
        if n > 0:
            try:
                self.physics.step(n)
            finally:
                self.now_ns += n * self.step_ns
            self.steps += n

    def _next_event(self, t_ns: int) -> int:
        capture = self._next_frame * self.mocap_period_ns
        event = min(capture, t_ns + 1)
        for side in self.robots:
            due = side.link.next_due_ns()
            if due is not None and due < event:
                event = due
        if self._radio_heap and self._radio_heap[0][0] < event:
            event = self._radio_heap[0][0]
        return event

    def advance_to(self, t_ns: int) -> None:
        """Step physics to the last step boundary <= ``t_ns``, applying every robot's commands,
        capturing every MoCap frame and every radio reading at their own instants on the way
        (at one instant: commands, then radio readings, then the frame)."""
        while (event := self._next_event(t_ns)) <= t_ns:
            self._step_to(event)
            for side in self.robots:
                if side.link.next_due_ns() == event:
                    _, left, right = side.link.pop()
                    side.body.set_wheel_speeds(left, right)
            while self._radio_heap and self._radio_heap[0][0] == event:
                _, i = heapq.heappop(self._radio_heap)
                self._capture_radio(i)
            if self._next_frame * self.mocap_period_ns == event:
                if self._next_frame >= self.frame_count:
                    raise ValueError(f"FleetPlant: frame {self._next_frame} is past the run's "
                                     f"{self.frame_count} frames")
                self.frames[self._next_frame] = self.measure(self._next_frame)
                self._next_frame += 1
        self._step_to(t_ns)

    def _capture_radio(self, i: int) -> None:
        side = self.robots[i]
        x, y, _ = side.body.pose()
        hx, hy = self.physics.target_position()
        side.ranging.capture(side.next_radio, math.hypot(x - hx, y - hy))
        side.next_radio += 1
        if side.next_radio < len(side.radio_times_ns):
            heapq.heappush(self._radio_heap, (side.radio_times_ns[side.next_radio], i))

    def measure(self, n: int) -> FleetFrame:
        """Frame n of every body from the physics' state now, and the robots in contact."""
        poses = self.true_poses()
        tx = ty = math.nan
        if self._target_noise is not None:
            hx, hy = self.physics.target_position()
            dx, dy = self._target_noise[n]
            tx, ty = hx + dx, hy + dy
        bodies = []
        for side, pose in zip(self.robots, poses, strict=True):
            frame = side.mocap.measure(n, *pose)
            if frame.valid and tx == tx:
                frame = frame._replace(target_x_m=tx, target_y_m=ty)
            bodies.append(frame)
        capture = n * self.mocap_period_ns
        for i, j in self.physics.robot_contacts():
            self.contacts.append((capture, i, j))
        return FleetFrame(n, capture, tuple(bodies), tx, ty, poses)

    def advance_near(self, t_ns: int) -> None:
        """``advance_to`` the physics step nearest ``t_ns``, but never past the next frame's
        capture instant (``twin serve`` takes the true poses there)."""
        next_capture = (self.now_ns // self.mocap_period_ns + 1) * self.mocap_period_ns
        self.advance_to(min(t_ns + self.step_ns // 2, next_capture - 1))

    def take_frame(self, n: int) -> FleetFrame | None:
        """The captured frame n (removed from the buffer), or None for n < 0 or not captured."""
        return self.frames.pop(n, None) if n >= 0 else None

    def discard_frames_before(self, n: int) -> None:
        """Drop the buffered frames older than n (the offline loop: no tick will read them)."""
        for old in [k for k in self.frames if k < n]:
            del self.frames[old]


def _start(scenario: Scenario) -> tuple[float, float, float, float]:
    r = scenario.robot
    return (r.x_m, r.y_m, r.heading_rad, 0.0 if r.start_from_rest else r.speed_mps)


def pair_distances(poses: tuple[Pose, ...]) -> np.ndarray:
    """Centre distances [m] of every pair i < j, in the order (0,1), (0,2), ..., (1,2), ..."""
    xy = np.asarray([p[:2] for p in poses], dtype=float)
    i, j = np.triu_indices(len(poses), k=1)
    return np.hypot(*(xy[i] - xy[j]).T)


__all__ = ["FleetFrame", "FleetPlant", "RobotSide", "pair_distances"]
