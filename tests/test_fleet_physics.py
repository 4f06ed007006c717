"""FleetPhysics: N Khepera IVs in one MuJoCo scene (docs/fleet.md, "Physics")."""

from __future__ import annotations

import math

import pytest

from twin import paths
from twin.errors import PhysicsInputError
from twin.robot import RobotModel
from twin.robot.physics import FleetPhysics, KheperaPhysics

DT = 0.002


def _distance(fleet: FleetPhysics, i: int, j: int) -> float:
    (xi, yi, _), (xj, yj, _) = fleet.robot(i).pose(), fleet.robot(j).pose()
    return math.hypot(xj - xi, yj - yi)


def _worst_gap_to_lone(fleet: FleetPhysics, lones: list[KheperaPhysics], duration_s: float,
                       block: int = 5) -> list[float]:
    """Largest position difference [m] of each fleet robot from its lone twin over the run."""
    worst = [0.0] * len(lones)
    while fleet.time_s < duration_s - 1e-9:
        fleet.step(block)
        for k, lone in enumerate(lones):
            lone.step(block)
            (x, y, _), (xl, yl, _) = fleet.robot(k).pose(), lone.pose()
            worst[k] = max(worst[k], math.hypot(x - xl, y - yl))
    return worst


def test_one_model_holds_every_robot_under_its_prefix_and_the_target_once():
    fleet = FleetPhysics(DT, ["khepera_a", "khepera_b", "khepera_c"])
    assert fleet.names == ("khepera_a", "khepera_b", "khepera_c")
    assert fleet.model.nu == 6  # two wheel actuators per robot
    lone = KheperaPhysics(DT)
    for i in range(3):
        robot = fleet.robot(i)
        assert robot.name == fleet.names[i]
        assert robot.body_radius_m == lone.body_radius_m == 0.07
        assert robot.wheel_base_m == lone.wheel_base_m
        assert robot.wheel_radius_m == lone.wheel_radius_m == 0.021
        assert robot.true_wheel_radius_m == lone.true_wheel_radius_m
        assert robot.max_wheel_speed_mps == lone.max_wheel_speed_mps
        # settled where a lone robot settles at this step, bit for bit
        assert robot.rest_height_m == lone.rest_height_m
        assert robot.pose() == (i * 1.0, 0.0, 0.0)  # the home layout
    assert fleet.robot_contacts() == ()
    assert fleet.time_s == 0.0


def test_robots_far_apart_each_move_exactly_as_a_lone_robot():
    """Each robot touching only the floor is its own constraint island: measured 0.0 m after
    5 s for every robot (with islands disabled the gap is 2e-11 .. 7e-10 m)."""
    starts = [(0.0, 0.0, 0.0, 0.1), (5.0, 5.0, 1.0, 0.1), (-5.0, 3.0, 2.0, 0.0)]
    commands = [(0.1, 0.12), (0.2, 0.15), (0.0, 0.3)]
    fleet = FleetPhysics(DT, ["a", "b", "c"])
    fleet.reset(starts)
    lones = []
    for k, (start, command) in enumerate(zip(starts, commands, strict=True)):
        lone = KheperaPhysics(DT)
        lone.reset(*start)
        lone.set_wheel_speeds(*command)
        fleet.robot(k).set_wheel_speeds(*command)
        lones.append(lone)
    worst = _worst_gap_to_lone(fleet, lones, 5.0)
    assert worst == [0.0, 0.0, 0.0]
    assert fleet.robot(1).pose() != lones[0].pose()  # the robots did move differently
    assert fleet.robot(0).wheel_speeds() == lones[0].wheel_speeds()


def test_robots_driven_head_on_do_not_pass_through_and_are_reported_touching():
    """Both push at 0.2 m/s into each other for 4 s; the soft shell contact gives way by
    5.2 mm at 2 ms (measured), the bound allows 8 mm."""
    fleet = FleetPhysics(DT, ["a", "b"])
    fleet.reset([(-0.3, 0.0, 0.0, 0.2), (0.3, 0.0, math.pi, 0.2)])
    for i in range(2):
        fleet.robot(i).set_wheel_speeds(0.2, 0.2)
    shell_gap_m = 2.0 * fleet.robot(0).body_radius_m
    closest, reported = math.inf, set()
    while fleet.time_s < 4.0:
        fleet.step(1)
        closest = min(closest, _distance(fleet, 0, 1))
        reported.update(fleet.robot_contacts())
    assert closest >= shell_gap_m - 0.008
    assert reported == {(0, 1)}
    assert fleet.robot_contacts() == ((0, 1),)  # still pressing at the end
    assert fleet.robot(0).pose()[0] < fleet.robot(1).pose()[0]
    assert _distance(fleet, 0, 1) < shell_gap_m + 0.001


def test_robots_apart_are_not_reported_touching_and_a_third_robot_is_not_named():
    fleet = FleetPhysics(DT, ["a", "b", "c"])
    fleet.reset([(0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (0.139, 0.0, math.pi)])
    fleet.step(10)
    assert fleet.robot_contacts() == ((0, 2),)


def test_each_robot_model_is_written_into_its_own_robot_only():
    big = RobotModel(wheel_radius_m=0.025, mass_kg=0.7)
    fleet = FleetPhysics(DT, ["a", "b"], robot_models=[None, big])
    assert fleet.robot(0).true_wheel_radius_m == 0.021
    assert fleet.robot(1).true_wheel_radius_m == 0.025
    assert fleet.robot_model_changes[0] == {}
    assert set(fleet.robot_model_changes[1]) >= {"wheel_radius_m", "mass_kg"}
    # the cached compiled fleet is copied: another fleet of the same names has the defaults
    assert FleetPhysics(DT, ["a", "b"]).robot(1).true_wheel_radius_m == 0.021
    lones = [KheperaPhysics(DT), KheperaPhysics(DT, robot_model=big)]
    fleet.reset([(0.0, 0.0, 0.0, 0.1), (0.0, 2.0, 0.0, 0.1)])
    for k, lone in enumerate(lones):
        lone.reset(0.0, 2.0 * k, 0.0, 0.1)
        lone.set_wheel_speeds(0.1, 0.1)
        fleet.robot(k).set_wheel_speeds(0.1, 0.1)
    assert _worst_gap_to_lone(fleet, lones, 1.0) == [0.0, 0.0]
    # same rim-speed command, larger true wheel: robot b went further
    assert fleet.robot(1).pose()[0] > fleet.robot(0).pose()[0] * 1.1


def test_ideal_fleet_is_ideal_for_every_robot_and_moves_as_a_lone_ideal_robot():
    """Ideal actuation (elliptic cones, impratio 100) is not bit-identical to the lone robot:
    measured 9.9e-15 m after 0.5 s (the default actuation: 0.0); the bound is 1e-12 m."""
    fleet = FleetPhysics(DT, ["a", "b"], ideal=True)
    lone = KheperaPhysics(DT, ideal=True)
    assert [fleet.robot(i).max_wheel_speed_mps for i in range(2)] == [math.inf, math.inf]
    fleet.reset([(0.0, 0.0, 0.0, 0.0), (0.0, 2.0, 0.0, 0.0)])
    lone.reset(0.0, 2.0, 0.0)
    fleet.robot(1).set_wheel_speeds(1.2, 1.0)  # above the real robot's 0.814 m/s limit
    lone.set_wheel_speeds(1.2, 1.0)
    gap = _worst_gap_to_lone(fleet, [KheperaPhysics(DT, ideal=True), lone], 0.5)
    assert gap[0] == 0.0
    assert gap[1] <= 1e-12
    assert fleet.robot(1).wheel_speeds()[0] == pytest.approx(1.2, rel=1e-3)


def test_target_markers_and_reset_are_the_lone_accessors():
    fleet = FleetPhysics(DT, ["a", "b"])
    fleet.place_markers((0.5, -0.25), 1.0, 0.8, 0.5)
    assert fleet.target_position() == (0.5, -0.25)
    fleet.reset([(1.0, 1.0, 0.5, 0.1), (-1.0, -1.0, -0.5)])
    assert fleet.target_position() == (0.5, -0.25)
    x, y, yaw = fleet.robot(0).pose()
    assert (x, y) == (1.0, 1.0)
    assert yaw == pytest.approx(0.5, abs=1e-12)
    assert fleet.robot(0).wheel_speeds() == pytest.approx((0.1, 0.1), abs=1e-12)
    assert fleet.robot(1).wheel_speeds() == (0.0, 0.0)
    fleet.step(50)
    assert fleet.time_s == pytest.approx(0.1, abs=1e-12)


@pytest.mark.parametrize(
    ("names", "value", "rule"),
    [
        (["a", "a"], "('a', 'a')", "unique"),
        (["a", "b__c"], "b__c", "without '__'"),
        (["a", "9b"], "9b", "[A-Za-z]"),
        ([], "[]", "non-empty"),
        ("ab", "ab", "non-empty sequence"),
    ],
)
def test_bad_names_are_refused_naming_the_value_and_the_rule(names, value, rule):
    with pytest.raises(PhysicsInputError) as caught:
        FleetPhysics(DT, names)
    text = str(caught.value)
    assert "names" in text and value in text and rule in text


def test_bad_starts_and_models_are_refused_naming_the_field():
    fleet = FleetPhysics(DT, ["a", "b"])
    with pytest.raises(PhysicsInputError, match="reset.starts"):
        fleet.reset([(0.0, 0.0, 0.0)])
    with pytest.raises(PhysicsInputError, match=r"reset\.starts\[1\]\.y_m"):
        fleet.reset([(0.0, 0.0, 0.0), (1.0, math.nan, 0.0)])
    with pytest.raises(PhysicsInputError, match=r"reset\.starts\[0\]"):
        fleet.reset([(0.0, 0.0), (1.0, 1.0, 0.0)])
    with pytest.raises(PhysicsInputError, match="robot_models"):
        FleetPhysics(DT, ["a", "b"], robot_models=[None])
    with pytest.raises(PhysicsInputError, match="physics.timestep_s"):
        FleetPhysics(0.0, ["a", "b"])
    with pytest.raises(PhysicsInputError, match="wheel_speeds_mps"):
        fleet.robot(0).set_wheel_speeds(math.inf, 0.0)


def test_a_scene_of_its_own_is_built_from_the_robot_file_it_includes(tmp_path):
    robot = (paths.SCENE_XML.parent / "khepera4.xml").read_text()
    (tmp_path / "robot_copy.xml").write_text(robot)
    scene = paths.SCENE_XML.read_text().replace('file="khepera4.xml"', 'file="robot_copy.xml"')
    (tmp_path / "scene.xml").write_text(scene)
    fleet = FleetPhysics(DT, ["a", "b"], scene_xml=tmp_path / "scene.xml")
    assert fleet.robot(1).pose() == (1.0, 0.0, 0.0)
    (tmp_path / "bare.xml").write_text(scene.replace('<include file="robot_copy.xml"/>', ""))
    with pytest.raises(ValueError, match="includes no file defining body 'khepera4'"):
        FleetPhysics(DT, ["a", "b"], scene_xml=tmp_path / "bare.xml")
