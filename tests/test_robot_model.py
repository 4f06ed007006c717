"""``[robot_model]``: the robot's true parameters, their MJCF defaults, ranges, and effect."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from twin.errors import ScenarioError
from twin.robot.hardware import WHEEL_RADIUS_M
from twin.robot.physics import KheperaPhysics, read_robot_model
from twin.robot.robot_model import KEYS, RobotModel
from twin.robot.robot_params import RANGES
from twin.scenario import load_scenario
from twin.sim.compiled import glue as compiled_loop
from twin.sim.loop import run_scenario

from .conftest import PAPER_MULTI

CHANGED = RobotModel(wheel_radius_m=0.0206, axle_track_m=0.107, motor_time_constant_s=0.02,
                     wheel_armature_kgm2=2e-4, wheel_accel_limit_radps2=100.0,
                     tyre_friction=0.8, mass_kg=0.6)


def test_defaults_are_the_mjcf_values_and_leave_the_model_untouched():
    physics = KheperaPhysics()
    assert physics.robot_model_changes == {}
    compiled = read_robot_model(physics.model)
    for key in KEYS:
        assert getattr(compiled, key) == pytest.approx(getattr(RobotModel(), key), rel=1e-6), key
    assert compiled.motor_time_constant_s == pytest.approx(0.00221275, rel=1e-12)


def test_every_parameter_is_written_and_reads_back():
    physics = KheperaPhysics(robot_model=CHANGED)
    assert set(physics.robot_model_changes) == set(KEYS)
    back = read_robot_model(physics.model)
    for key in KEYS:
        assert getattr(back, key) == pytest.approx(getattr(CHANGED, key), rel=1e-9), key
    assert physics.true_wheel_radius_m == 0.0206
    assert physics.wheel_radius_m == WHEEL_RADIUS_M  # the set-points keep the nominal radius
    assert physics.wheel_base_m == pytest.approx(0.107)


def test_a_smaller_wheel_drives_slower_on_the_same_commands():
    """Same set-point (nominal rim speed 0.3 m/s): the ground speed scales with R_true / R."""
    distance = {}
    for radius in (0.021, 0.0206):
        physics = KheperaPhysics(robot_model=RobotModel(wheel_radius_m=radius))
        physics.reset(0.0, 0.0, 0.0, 0.3)
        physics.set_wheel_speeds(0.3, 0.3)
        physics.step(1000)  # 2 s
        distance[radius] = physics.pose()[0]
        assert physics.wheel_speeds()[0] == pytest.approx(0.3, rel=1e-3)  # encoder rim speed
    assert distance[0.0206] / distance[0.021] == pytest.approx(0.0206 / 0.021, rel=2e-3)


def test_axle_track_sets_the_turn_rate():
    rates = {}
    for track in (0.1054, 0.12):
        physics = KheperaPhysics(robot_model=RobotModel(axle_track_m=track))
        physics.reset_rolling(0.0, 0.0, 0.0, 0.2, 0.3)
        physics.set_wheel_speeds(0.2, 0.3)
        physics.step(500)
        start = physics.pose()[2]
        physics.step(500)
        rates[track] = (physics.pose()[2] - start) / 1.0
    assert rates[0.1054] == pytest.approx(0.1 / 0.1054, rel=5e-3)
    assert rates[0.12] == pytest.approx(0.1 / 0.12, rel=5e-3)


def test_motor_time_constant_sets_the_wheel_response():
    """A small step of the set-point: the wheel rate reaches 1 - 1/e of it after about tau."""
    physics = KheperaPhysics(robot_model=RobotModel(motor_time_constant_s=0.05))
    physics.reset(0.0, 0.0, 0.0, 0.3)
    physics.set_wheel_speeds(0.31, 0.31)
    physics.step(25)  # 50 ms
    fraction = (physics.wheel_speeds()[0] - 0.3) / 0.01
    assert fraction == pytest.approx(1 - math.exp(-1), abs=0.1)


@pytest.mark.parametrize("key", KEYS)
def test_out_of_range_values_are_refused_naming_the_key(key):
    low, high = RANGES[key]
    for bad in (low * 0.5, high * 2.0):
        with pytest.raises(ScenarioError) as info:
            load_scenario(PAPER_MULTI, {f"robot_model.{key}": bad})
        assert info.value.key == f"robot_model.{key}"
        assert "must be in" in str(info.value)
    with pytest.raises(ScenarioError, match="unknown key"):
        load_scenario(PAPER_MULTI, {"robot_model.wheel_radius": 0.02})


def test_the_scenario_carries_and_resolves_the_section():
    scenario = load_scenario(PAPER_MULTI, {"robot_model.wheel_radius_m": 0.0206})
    assert scenario.robot_model == dataclasses.replace(RobotModel(), wheel_radius_m=0.0206)
    assert scenario.resolved["robot_model"]["wheel_radius_m"] == 0.0206
    assert load_scenario(PAPER_MULTI).robot_model == RobotModel()


@pytest.mark.skipif(not compiled_loop.available(), reason="compiled loop not built")
def test_the_compiled_loop_gives_the_python_floats_with_a_changed_model():
    overrides = {"duration_s": 8.0, **{f"robot_model.{k}": getattr(CHANGED, k) for k in KEYS}}
    scenario = load_scenario(PAPER_MULTI, overrides)
    python = run_scenario(scenario, engine="python")
    compiled = run_scenario(scenario, engine="compiled")
    default = run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 8.0}), engine="python")
    a, b = python.trace.view(), compiled.trace.view()
    assert [n for n in a if not np.array_equal(a[n], b[n], equal_nan=True)] == []
    assert not np.array_equal(a["x_m"], default.trace.view()["x_m"])
