"""Scenario loading: defaults, both forms of position and direction, overrides, every bad input."""

from __future__ import annotations

import math

import pytest
import tomli_w

from twin.errors import ScenarioError, ScenarioFileError
from twin.scenario import load_scenario, parse_overrides, scenario_to_dict

from .conftest import PAPER_MULTI

MINIMAL = """
name = "t"
duration_s = 10.0
[robot]
x_m = 1.0
y_m = 0.8
bearing_deg = 38.0
speed_mps = 0.6
[circles]
desired_m = 1.0
auxiliary_m = 0.7
safety_m = 0.4
[controller]
delta = 0.5
kappa = 0.015
"""


def test_paper_scenario_loads_with_lab_defaults():
    s = load_scenario(PAPER_MULTI)
    assert s.initial_range_m == pytest.approx(math.hypot(1.0, 0.8))
    assert math.degrees(s.initial_bearing_rad) == pytest.approx(38.0)
    assert s.mocap.rate_hz == 100 and s.controller.rate_hz == 50
    assert s.mocap.latency_s == 0.006 and s.link.latency_s == 0.010
    assert s.mocap.position_noise_m == 0.0003
    assert s.mocap.yaw_noise_rad == pytest.approx(math.radians(0.1))
    assert s.physics.timestep_s == 0.002 and not s.robot.start_from_rest


def test_polar_position_and_heading_give_the_same_pose(write_scenario):
    cart = load_scenario(write_scenario(MINIMAL))
    polar = load_scenario(
        write_scenario(MINIMAL, "b.toml"),
        {
            "robot.range_m": cart.initial_range_m,
            "robot.angle_deg": math.degrees(math.atan2(0.8, 1.0)),
            "robot.heading_deg": math.degrees(cart.robot.heading_rad),
        },
    )
    assert polar.robot.x_m == pytest.approx(1.0)
    assert polar.robot.y_m == pytest.approx(0.8)
    assert polar.initial_bearing_rad == pytest.approx(cart.initial_bearing_rad)


def test_single_polar_override_replaces_cartesian_form(write_scenario):
    s = load_scenario(write_scenario(MINIMAL), ["robot.range_m=0.9"])
    assert s.initial_range_m == pytest.approx(0.9)
    assert math.atan2(s.robot.y_m, s.robot.x_m) == pytest.approx(math.atan2(0.8, 1.0))


def test_overrides_parse_toml_values_and_bare_words():
    assert parse_overrides(["controller.kappa=0.05", "controller.law=cao", "seed=3"]) == {
        "controller.kappa": 0.05,
        "controller.law": "cao",
        "seed": 3,
    }


def test_resolved_scenario_round_trips(write_scenario, tmp_path):
    s = load_scenario(write_scenario(MINIMAL), ["duration_s=5", "mocap.latency_s=0.02"])
    again = tmp_path / "resolved.toml"
    again.write_text(tomli_w.dumps(scenario_to_dict(s)))
    s2 = load_scenario(again)
    assert s2.duration_s == 5 and s2.mocap.latency_s == 0.02
    assert s2.robot == s.robot and s2.controller == s.controller


@pytest.mark.parametrize(
    ("override", "key", "words"),
    [
        ({"controller.rate_hz": -5.0}, "controller.rate_hz", "> 0"),
        ({"controller.rate_hz": 200.0}, "controller.rate_hz", "mocap.rate_hz"),
        ({"physics.timestep_s": 0.003}, "physics.timestep_s", "divide"),
        ({"robot.range_m": 0.3}, "robot", "safety circle"),
        ({"robot.speed_mps": 0.9}, "robot.speed_mps", "wheel limit"),
        ({"circles.auxiliary_m": 0.45}, "circles", "Assumption 1"),
        ({"circles.safety_m": 0.8}, "circles", "Assumption 1"),
        ({"controller.law": "pid"}, "controller.law", '"blf", "cao" or "package.module:attribute"'),
        ({"controller.direction": "left"}, "controller.direction", '"cw" or "ccw"'),
        ({"controller.kappa": "big"}, "controller.kappa", "number"),
        ({"controller.jitter_s": 0.011}, "controller.jitter_s", "half the period"),
        ({"mocap.dropout_rate": 1.5}, "mocap.dropout_rate", "[0, 1)"),
        ({"mocap.position_noise_m": -1.0}, "mocap.position_noise_m", ">= 0"),
        ({"controller.stale_after_s": 0.005}, "controller.stale_after_s", "MoCap period"),
        ({"robot.start_from_rest": 1}, "robot.start_from_rest", "bool"),
        ({"duration_s": 0.0}, "duration_s", "> 0"),
        ({"seed": -1}, "seed", "2^63"),
        ({"robot.colour": "red"}, "robot.colour", "unknown key"),
        ({"rocket.x_m": 1.0}, "rocket.x_m", "unknown section"),
        ({"mocap.blackouts_s": [[2.0, 1.0]]}, "mocap.blackouts_s[0]", "start_s < end_s"),
    ],
)
def test_bad_input_names_key_value_and_rule(write_scenario, override, key, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(MINIMAL), override)
    assert info.value.key == key
    assert words in str(info.value)
    assert str(info.value).startswith(key)


def test_both_direction_forms_is_an_error(write_scenario):
    text = MINIMAL.replace("bearing_deg = 38.0", "bearing_deg = 38.0\nheading_deg = 0.0")
    with pytest.raises(ScenarioError, match="exactly one of bearing_deg or heading_deg"):
        load_scenario(write_scenario(text))


def test_missing_required_key(write_scenario):
    with pytest.raises(ScenarioError, match="circles.safety_m = None: is required"):
        load_scenario(write_scenario(MINIMAL.replace("safety_m = 0.4", "")))


def test_blf_needs_delta_and_kappa_but_cao_does_not(write_scenario):
    text = MINIMAL.replace("delta = 0.5", "")
    with pytest.raises(ScenarioError, match="controller.delta"):
        load_scenario(write_scenario(text))
    assert (
        load_scenario(write_scenario(text, "c.toml"), {"controller.law": "cao"}).controller.law
        == "cao"
    )


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioFileError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioFileError, match="not valid TOML"):
        load_scenario(bad)


@pytest.mark.parametrize(
    ("expect", "words"),
    [
        ("bogus_field = 1", "unknown summary field"),
        ("aux_entries = { least = 2 }", "bounds must be"),
        ("final_range_m = { min = 2.0, max = 1.0 }", "min must not exceed max"),
        ("final_range_m = { approx = 1.0 }", "approx needs a tol"),
    ],
)
def test_bad_expectations(write_scenario, expect, words):
    with pytest.raises(ScenarioError, match=words):
        load_scenario(write_scenario(MINIMAL + "\n[expect]\n" + expect + "\n"))
