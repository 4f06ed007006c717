"""Law "blf_spaced": the priority lane rule (``twin.control.spacing``) and its built-in law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.control import BLFParams
from twin.control.circles import Circles
from twin.control.inputs import ParameterError
from twin.control.spacing import (
    IN_LANE,
    LaneState,
    NeighbourReading,
    SpacingParams,
    lane_params,
    nearest,
    step_lane,
)
from twin.errors import ScenarioError
from twin.law import BUILTIN_LAWS, Measurement
from twin.law.builtin import BLFLaw, SpacedBLFLaw
from twin.law.record import LawContext, Neighbour
from twin.scenario import load_scenario
from twin.scenario.design import certificate_for
from twin.sim.fleet import run_fleet

CIRCLES = Circles(1.0, 0.7, 0.4)
BLF = BLFParams(CIRCLES, 0.6, 0.5, 0.05)
P = SpacingParams(BLF, near_m=0.4, lane_m=0.25, hold_s=3.0)
TWO = "scenarios/fleet_two.toml"


def near(distance_m: float, range_m: float) -> NeighbourReading:
    return NeighbourReading(distance_m, range_m)


# --- the rule's maths -------------------------------------------------------------------------


def test_the_robot_farther_from_the_target_yields_to_a_near_neighbour():
    out = step_lane(IN_LANE, 1.0, 1.10, [near(0.3, 1.00)], P)
    assert out.out and math.isnan(out.clear_since_s)
    assert step_lane(IN_LANE, 1.0, 1.00, [near(0.3, 1.10)], P) is IN_LANE  # it has priority
    assert step_lane(IN_LANE, 1.0, 1.10, [near(0.5, 1.00)], P) is IN_LANE  # not near


def test_equal_ranges_both_yield_and_unknown_neighbours_are_ignored():
    assert step_lane(IN_LANE, 0.0, 1.0, [near(0.2, 1.0)], P).out
    assert step_lane(IN_LANE, 0.0, 1.1, [near(math.nan, 1.0)], P) is IN_LANE
    assert step_lane(IN_LANE, 0.0, 1.1, [near(0.2, math.nan)], P) is IN_LANE
    assert step_lane(IN_LANE, 0.0, 1.1, [], P) is IN_LANE


def test_the_outer_lane_holds_for_hold_s_after_the_last_near_tick():
    state = step_lane(IN_LANE, 0.0, 1.1, [near(0.3, 1.0)], P)
    state = step_lane(state, 1.0, 1.2, [near(0.35, 1.2)], P)  # near, neighbour farther: stays out
    assert state.out and math.isnan(state.clear_since_s)
    state = step_lane(state, 2.0, 1.25, [near(0.45, 1.0)], P)  # clear from t = 2
    assert state == LaneState(True, 2.0)
    state = step_lane(state, 4.98, 1.25, [near(0.6, 1.0)], P)
    assert state == LaneState(True, 2.0)
    state = step_lane(state, 5.0, 1.25, [near(0.6, 1.0)], P)  # 3 s clear: back on C_d
    assert state is IN_LANE
    again = step_lane(LaneState(True, 2.0), 3.0, 1.25, [near(0.3, 1.0)], P)  # near again
    assert again.out and math.isnan(again.clear_since_s)


def test_a_robot_whose_near_neighbour_moved_out_past_it_goes_back():
    """Both yielded (pushed apart in contact): the one nearer the target returns after hold_s."""
    state = step_lane(LaneState(True, math.nan), 10.0, 1.10, [near(0.15, 1.30)], P)
    assert state == LaneState(True, 10.0)
    assert step_lane(state, 13.0, 1.05, [near(0.2, 1.28)], P) is IN_LANE
    other = step_lane(LaneState(True, math.nan), 10.0, 1.30, [near(0.15, 1.10)], P)
    assert other.out and math.isnan(other.clear_since_s)  # the outer one stays out


def test_hold_zero_returns_at_the_first_clear_tick():
    p = SpacingParams(BLF, hold_s=0.0)
    assert step_lane(LaneState(True, math.nan), 7.0, 1.2, [near(1.0, 1.0)], p) is IN_LANE


def test_the_outer_lane_moves_only_the_desired_circle():
    outer = lane_params(LaneState(True, math.nan), P)
    assert outer.circles == Circles(1.25, 0.7, 0.4)
    assert (outer.speed_mps, outer.delta, outer.kappa) == (0.6, 0.5, 0.05)
    assert lane_params(IN_LANE, P) is BLF
    assert nearest([near(0.9, 1.0), near(math.nan, 1.0), near(0.3, 2.0)]) == 0.3
    assert math.isnan(nearest([]))


@pytest.mark.parametrize(("key", "value"), [("near_m", 0.0), ("lane_m", -0.1),
                                            ("hold_s", -1.0), ("near_m", math.inf),
                                            ("lane_m", True)])
def test_bad_parameters_name_their_key(key, value):
    with pytest.raises(ParameterError) as info:
        SpacingParams(BLF, **{key: value})
    assert info.value.key == key


# --- the built-in law -------------------------------------------------------------------------


def measurement(r: float, rdot: float, neighbours=()) -> Measurement:
    return Measurement(1.0, 0.02, r, rdot, math.nan, 0.6, CIRCLES, "cw", {},
                       neighbours=tuple(neighbours))


def test_without_neighbours_the_law_is_the_papers_float_for_float():
    context = LawContext(CIRCLES, 0.6, "cw", 50.0, "range_only", 1)
    spaced = SpacedBLFLaw({"delta": 0.5, "kappa": 0.05}, context)
    paper = BLFLaw({"delta": 0.5, "kappa": 0.05}, context)
    for r in np.linspace(0.5, 2.5, 17):
        for rdot in np.linspace(-0.6, 0.6, 9):
            a, b = spaced(measurement(float(r), float(rdot))), paper(measurement(float(r),
                                                                                 float(rdot)))
            assert a.turn_rate_radps == b.turn_rate_radps
            assert (a.eta == b.eta) or (math.isnan(a.eta) and math.isnan(b.eta))
            assert a.diagnostics["lane"] == 0.0


def test_a_near_neighbour_with_priority_moves_the_law_to_the_outer_lane():
    context = LawContext(CIRCLES, 0.6, "cw", 50.0, "range_only", 1)
    law = SpacedBLFLaw({"delta": 0.5, "kappa": 0.05, "lane_m": 0.3}, context)
    other = Neighbour("b", 0.25, 0.95, 0.99)
    out = law(measurement(1.0, 0.0, [other]))
    assert out.diagnostics == {"lane": 1.0, "nearest_m": 0.25}
    outer = BLFParams(Circles(1.3, 0.7, 0.4), 0.6, 0.5, 0.05)
    paper = BLFLaw({"delta": 0.5, "kappa": 0.05}, context)
    from twin.control import blf_range_only_scalar
    assert out.turn_rate_radps == blf_range_only_scalar(1.0, 0.0, outer)[0]
    assert out.turn_rate_radps > paper(measurement(1.0, 0.0)).turn_rate_radps  # turns outward
    law.reset()
    assert law.state is IN_LANE
    assert "blf_spaced" in BUILTIN_LAWS


def test_scenario_keys_validate_with_clear_errors():
    spaced = {"controller.law": "blf_spaced"}
    assert load_scenario(TWO, spaced).controller.law == "blf_spaced"
    with pytest.raises(ScenarioError, match=r"controller\.params\.gap_m.*not a key of law = "
                       r'"blf_spaced"'):
        load_scenario(TWO, {**spaced, "controller.params.gap_m": 0.3})
    with pytest.raises(ScenarioError, match=r"controller\.params\.near_m.*must be a number"):
        load_scenario(TWO, {**spaced, "controller.params.near_m": "far"})
    with pytest.raises(ScenarioError, match=r"near_m = -0\.2 must be a finite number > 0"):
        load_scenario(TWO, {**spaced, "controller.params.near_m": -0.2})


def test_the_spaced_law_is_never_certified_and_says_why():
    scenario = load_scenario(TWO, {"controller.law": "blf_spaced"})
    members = [m.scenario for m in scenario.fleet.members]
    cert = certificate_for(members[0])
    assert not cert.certified
    assert "blf_spaced" in cert.reasons[0]
    assert certificate_for(load_scenario(TWO).fleet.members[0].scenario).certified


# --- a fleet run: the paper's law touches, the lane rule does not --------------------------------

MERGE = {"duration_s": 8.0, "robots.0.range_m": 1.0, "robots.0.angle_deg": 0.0,
         "robots.0.bearing_deg": 90.0, "robots.1.range_m": 1.2, "robots.1.angle_deg": -30.0,
         "robots.1.bearing_deg": 20.0}
"""khepera1 on C_d; khepera2 outside it, 30 deg ahead, heading in to merge where khepera1 is
then."""


def test_two_robots_merging_onto_the_circle_touch_on_the_papers_law_not_with_the_lane():
    paper = run_fleet(load_scenario(TWO, MERGE)).summary["fleet"]
    assert paper["touched"] and paper["min_robot_distance_m"] < 0.145
    spaced = run_fleet(load_scenario(TWO, {**MERGE, "controller.law": "blf_spaced",
                                           "fleet.neighbour_ranges": True}))
    figures = spaced.summary["fleet"]
    assert not figures["touched"] and figures["min_robot_distance_m"] > 0.3
    views = [spaced.robots[name].trace.view() for name in ("khepera1", "khepera2")]
    lanes = [np.nan_to_num(v["law_lane"]) for v in views]
    assert sorted(float(lane.max()) for lane in lanes) == [0.0, 1.0]  # one robot yielded
    out, stays = (0, 1) if lanes[0].max() == 1.0 else (1, 0)
    first = int(np.argmax(lanes[out] == 1.0))  # it was the farther one when it yielded
    assert views[out]["range_meas_m"][first] >= views[stays]["range_meas_m"][first] - 0.05


def test_without_the_shared_ranges_the_lane_rule_is_the_papers_law():
    """The ablation: neighbour_ranges off, law "blf_spaced" gives the paper's law's numbers."""
    short = {**MERGE, "duration_s": 4.0}
    paper = run_fleet(load_scenario(TWO, short))
    blind = run_fleet(load_scenario(TWO, {**short, "controller.law": "blf_spaced"}))
    for name in ("khepera1", "khepera2"):
        a, b = paper.robots[name].trace.view(), blind.robots[name].trace.view()
        np.testing.assert_array_equal(a["x_m"], b["x_m"])
        np.testing.assert_array_equal(a["turn_rate_cmd_radps"], b["turn_rate_cmd_radps"])
    assert paper.summary["fleet"]["min_robot_distance_m"] == \
        blind.summary["fleet"]["min_robot_distance_m"]
