"""``[target] motion``: the path H(t) every reader shares, and its keys' validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.errors import ScenarioError
from twin.scenario import load_scenario
from twin.scenario.target_motion import target_path

from .conftest import PAPER_MULTI

WALK = {"target.motion": "random_walk", "target.speed_mps": 0.3, "target.heading_deg": 30.0,
        "target.turn_rate_max_radps": 2.0, "target.turn_interval_s": 0.5}


def test_a_still_target_is_the_papers_and_never_moves():
    path = target_path(load_scenario(PAPER_MULTI))
    assert not path.moving and path.position(37.0) == (0.0, 0.0)


def test_constant_velocity_and_waypoints_are_where_they_say():
    s = load_scenario(PAPER_MULTI, {"target.motion": "constant_velocity",
                                    "target.velocity_mps": [0.1, -0.05]})
    assert target_path(s).position(20.0) == pytest.approx((2.0, -1.0))
    assert target_path(s).velocity(5.0) == pytest.approx((0.1, -0.05))
    s = load_scenario(PAPER_MULTI, {"target.motion": "waypoints",
                                    "target.waypoints": [[0, 0, 0], [10, 1, 0], [20, 1, 2]]})
    path = target_path(s)
    assert path.position(5.0) == pytest.approx((0.5, 0.0))
    assert path.position(15.0) == pytest.approx((1.0, 1.0))
    assert path.position(100.0) == pytest.approx((1.0, 2.0)) and path.velocity(30.0) == (0, 0)


def test_a_random_walk_keeps_its_speed_and_turn_limits_and_its_seed():
    a = target_path(load_scenario(PAPER_MULTI, WALK))
    step = np.diff(a.xy_m, axis=0)
    speed = np.hypot(step[:, 0], step[:, 1]) / np.diff(a.times_s)
    assert speed == pytest.approx(0.3, rel=1e-6)
    heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    assert heading[0] == pytest.approx(math.radians(30.0), abs=2e-3)
    assert np.abs(np.diff(heading) / np.diff(a.times_s)[1:]).max() <= 2.0 + 1e-6
    again = target_path(load_scenario(PAPER_MULTI, WALK))
    other = target_path(load_scenario(PAPER_MULTI, {**WALK, "seed": 5}))
    assert np.array_equal(a.xy_m, again.xy_m) and not np.array_equal(a.xy_m, other.xy_m)


@pytest.mark.parametrize(("overrides", "field", "rule"), [
    ({"target.motion": "teleport"}, "target.motion", "must be one of"),
    ({"target.motion": "constant_velocity"}, "target.velocity_mps", "is required"),
    ({"target.velocity_mps": [0.1, 0.0]}, "target.velocity_mps", "applies only with"),
    ({"target.motion": "constant_velocity", "target.velocity_mps": [0.1]},
     "target.velocity_mps", "two finite numbers"),
    ({"target.motion": "waypoints", "target.waypoints": [[0, 0, 0], [0, 1, 0]]},
     "target.waypoints[1]", "increase strictly"),
    ({"target.motion": "waypoints", "target.waypoints": [[1, 0, 0], [2, 1, 0]]},
     "target.waypoints[0]", "must be [0, target.x_m, target.y_m]"),
    ({**WALK, "target.speed_mps": -1.0}, "target.speed_mps", "must be in"),
])
def test_bad_motion_keys_name_the_key_the_value_and_the_rule(overrides, field, rule):
    with pytest.raises(ScenarioError) as caught:
        load_scenario(PAPER_MULTI, overrides)
    assert caught.value.key == field and rule in str(caught.value)
