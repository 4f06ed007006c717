"""Geofence, wheel clamp and loop-timing figures of the lab runner."""

from __future__ import annotations

import math

import pytest

from twin.lab.interlocks import Geofence, LoopTiming, clamp_command
from twin.paths import DEFAULT_SCENARIO
from twin.robot.drive import WheelCommand
from twin.robot.mocap import MocapFrame
from twin.scenario import load_scenario


def frame_at(x: float, y: float, valid: bool = True) -> MocapFrame:
    return MocapFrame(1, 0, 0, x, y, 0.0, valid)


def test_geofence_inner_outer_and_nan():
    scenario = load_scenario(DEFAULT_SCENARIO, {"lab.geofence_margin_m": 0.05,
                                                "lab.arena_radius_m": 2.0})
    fence = Geofence(scenario)
    assert fence.inner_m == pytest.approx(0.45)  # r_s = 0.4 plus the margin
    assert fence.violation(frame_at(0.46, 0.0)) is None
    assert "r_s + margin" in fence.violation(frame_at(0.0, -0.44))
    assert "arena radius" in fence.violation(frame_at(1.5, 1.5))
    assert fence.violation(frame_at(math.nan, math.nan, valid=False)) is None
    assert fence.violation(None) is None


def test_geofence_follows_the_measured_target_and_holds_it_while_occluded():
    """With the target tracked (``--target-body``), the fence is about the measured H: a robot
    0.3 m from a target that moved to (2, 0) is inside r_s, though 2.3 m from H(0)."""
    scenario = load_scenario(DEFAULT_SCENARIO, {"lab.geofence_margin_m": 0.05,
                                                "lab.arena_radius_m": 5.0})
    fence = Geofence(scenario)
    moved = MocapFrame(1, 0, 0, 2.3, 0.0, 0.0, True, 2.0, 0.0)
    assert "r_s + margin" in fence.violation(moved)
    occluded_target = MocapFrame(2, 0, 0, 2.3, 0.0, 0.0, True, math.nan, math.nan)
    assert "r_s + margin" in fence.violation(occluded_target)  # the newest measured H
    assert fence.violation(MocapFrame(3, 0, 0, 3.0, 0.0, 0.0, True, 2.0, 0.0)) is None


def test_clamp_command():
    command = WheelCommand(1000, -50, 0.6781, -0.0339, False)
    clamped = clamp_command(command, 600)
    assert (clamped.left_units, clamped.right_units, clamped.saturated) == (600, -50, True)
    assert clamped.left_mps == pytest.approx(600 * 0.0006781)
    assert clamp_command(command, 1200) is command
    assert clamp_command(WheelCommand(-900, 0, -0.61, 0.0, False), 600).left_units == -600


def test_loop_timing_report():
    timing = LoopTiming(0.02, 0.005, lateness_s=[0.001, 0.002, 0.009], rtt_s=[0.001, 0.003])
    report = timing.report()
    assert report["late_ticks"] == 1
    assert report["tick_late_max_s"] == pytest.approx(0.009)
    assert report["robot_rtt_mean_s"] == pytest.approx(0.002)
    assert LoopTiming(0.02, 0.005).report()["tick_late_mean_s"] is None
