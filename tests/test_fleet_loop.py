"""The fleet loop (``twin.sim.fleet``): several robots on one MuJoCo scene, each on its own loop.

Fleet scenarios are built here from single-robot members (``FleetConfig``), so the loop is
tested apart from the ``[[robots]]`` parse.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from twin.errors import ScenarioError
from twin.law import Measurement
from twin.scenario import FleetConfig, FleetMember, Scenario, load_scenario
from twin.sim import fleet_plant
from twin.sim.fleet import run_fleet
from twin.sim.loop import run_scenario
from twin.trace.columns import PAIRS

BASE = "scenarios/paper_single_entry.toml"


def member(name: str, **changes) -> FleetMember:
    base = {"duration_s": 12.0, "robot.x_m": None, "robot.y_m": None, "robot.bearing_deg": None}
    return FleetMember(name, load_scenario(BASE).replace({**base, **changes}))


def fleet(*members: FleetMember, share: bool = False) -> Scenario:
    first = members[0].scenario
    return dataclasses.replace(first, fleet=FleetConfig(tuple(members), neighbour_ranges=share))


def apart(duration_s: float = 12.0) -> Scenario:
    """Two robots on opposite sides of H, 4 m apart, with their own seeds."""
    a = member("a", **{"robot.range_m": 2.0, "robot.angle_deg": 0.0, "robot.bearing_deg": 90.0,
                       "seed": 3, "duration_s": duration_s})
    b = member("b", **{"robot.range_m": 2.0, "robot.angle_deg": 180.0,
                       "robot.bearing_deg": 90.0, "seed": 4, "duration_s": duration_s})
    return fleet(a, b)


@pytest.fixture(scope="module")
def apart_run():
    return run_fleet(apart())


def test_robots_far_apart_move_as_their_single_runs(apart_run):
    """Two robots that never meet follow their single-robot runs (same seed, Python loop): the
    scene couples them only through contacts, the event order changes nothing."""
    scenario = apart()
    for m in scenario.fleet.members:
        alone = run_scenario(m.scenario, engine="python").trace.view()
        mine = apart_run.robots[m.name].trace.view()
        assert mine["t_ns"].tolist() == alone["t_ns"].tolist()
        error = np.hypot(mine["x_m"] - alone["x_m"], mine["y_m"] - alone["y_m"])
        assert error.max() < 1e-6, f"{m.name}: {error.max():.3g} m from its single run"


def test_fleet_summary_holds_every_robot_and_the_pair_figures(apart_run):
    s = apart_run.summary
    assert s["status"] == "ok" and s["robot_count"] == 2
    assert set(s["robots"]) == {"a", "b"}
    assert s["min_range_m"] == min(r["min_range_m"] for r in s["robots"].values())
    pairs = apart_run.pairs
    f = s["fleet"]
    assert f["min_robot_distance_m"] == pytest.approx(pairs["min_distance_m"].min())
    assert f["closest_pair"] == ["a", "b"] and not f["touched"]
    assert f["min_robot_distance_m"] > 1.0  # opposite sides of a 1 m orbit, 4 m apart at start
    # a capture every MoCap period (100 Hz) over the run
    assert pairs["t_s"].size == pytest.approx(12.0 * 100, abs=2)
    assert np.all(np.diff(pairs["t_ns"]) == 10_000_000)


def test_same_scenario_same_numbers(apart_run):
    again = run_fleet(apart())
    for name, result in apart_run.robots.items():
        for column in ("x_m", "y_m", "turn_rate_cmd_radps", "range_meas_m"):
            assert np.array_equal(result.trace.view()[column],
                                  again.robots[name].trace.view()[column], equal_nan=True)


def test_head_on_robots_touch_and_do_not_pass_through():
    """Two robots driven at each other along one line collide in MuJoCo: the summary says they
    touched, when, and which pair; their centres never come closer than the shells allow."""
    straight = {"controller.law": STRAIGHT, "controller.delta": None, "controller.kappa": None}
    a = member("a", **straight, **{"robot.x_m": 3.0, "robot.y_m": 3.0, "robot.heading_deg": 0.0,
                       "robot.speed_mps": 0.3, "circles.desired_m": 0.5,
                       "circles.auxiliary_m": 0.35, "circles.safety_m": 0.2, "duration_s": 4.0})
    b = member("b", **straight, **{"robot.x_m": 3.6, "robot.y_m": 3.0, "robot.heading_deg": 180.0,
                       "robot.speed_mps": 0.3, "circles.desired_m": 0.5,
                       "circles.auxiliary_m": 0.35, "circles.safety_m": 0.2, "duration_s": 4.0})
    result = run_fleet(fleet(a, b))
    f = result.summary["fleet"]
    assert f["touched"] and f["contact_time_s"] is not None
    assert f["mujoco_contact_pairs"] == [["a", "b"]]
    assert f["min_robot_distance_m"] > 0.12  # two 70 mm shells, soft contact


SEEN: list[Measurement] = []
STRAIGHT = "tests.test_fleet_loop:straight_law"


def straight_law(m: Measurement) -> float:
    """Drives straight and keeps what it was given."""
    SEEN.append(m)
    return 0.0


def test_a_law_reads_its_neighbours_where_the_scenario_shares_them():
    SEEN.clear()
    a = member("a", **{"robot.range_m": 2.0, "robot.angle_deg": 0.0, "robot.bearing_deg": 90.0,
                       "controller.law": STRAIGHT, "controller.delta": None,
                       "controller.kappa": None, "duration_s": 2.0})
    b = member("b", **{"robot.range_m": 2.5, "robot.angle_deg": 90.0, "robot.bearing_deg": 90.0,
                       "duration_s": 2.0, "seed": 9})
    result = run_fleet(fleet(a, b, share=True))
    assert result.summary["status"] == "ok"
    late = SEEN[-1]
    (other,) = late.neighbours
    assert other.name == "b"
    true = result.pairs["distance_a__b_m"]
    t = result.pairs["t_s"]
    expected = true[np.argmin(np.abs(t - other.time_s))]
    assert other.distance_m == pytest.approx(expected, abs=0.003)  # MoCap noise 0.3 mm a body
    b_range = result.robots["b"].trace.view()["range_meas_m"]
    assert other.range_m in set(b_range.tolist())


def test_neighbours_are_empty_unless_shared():
    SEEN.clear()
    a = member("a", **{"robot.range_m": 2.0, "robot.angle_deg": 0.0, "robot.bearing_deg": 90.0,
                       "controller.law": STRAIGHT, "controller.delta": None,
                       "controller.kappa": None, "duration_s": 1.0})
    b = member("b", **{"robot.range_m": 2.0, "robot.angle_deg": 180.0,
                       "robot.bearing_deg": 90.0, "duration_s": 1.0})
    run_fleet(fleet(a, b))
    assert SEEN and all(m.neighbours == () for m in SEEN)


def test_the_compiled_loop_is_refused_for_a_fleet_before_any_work():
    with pytest.raises(ScenarioError, match="several robots run on the Python loop"):
        run_fleet(apart(), engine="compiled")


class Blocks:
    def __init__(self):
        self.blocks, self.opened, self.closed = [], 0, []

    def open(self, info):
        self.info = info
        self.opened += 1

    def write(self, block):
        self.blocks.append(block)

    def close(self, summary):
        self.closed.append(summary)


def test_sinks_see_each_robot_tagged_and_the_pair_blocks():
    sink = Blocks()
    result = run_fleet(apart(5.0), [sink])
    assert sink.opened == 1 and len(sink.closed) == 1
    assert sink.info.robots == ("a", "b")
    rows = {"a": 0, "b": 0, PAIRS: 0}
    for block in sink.blocks:
        rows[block.robot] += block.stop - block.start
    assert rows["a"] == result.robots["a"].trace.n and rows["b"] == result.robots["b"].trace.n
    assert rows[PAIRS] == result.pairs["t_s"].size
    assert sink.closed[0]["fleet"]["robots"] == ["a", "b"]


def test_a_diverging_fleet_ends_with_an_error_summary_not_a_traceback(monkeypatch):
    """A NaN in the physics after 2 s (MuJoCo's own warning): every robot's trace so far, an
    error event in each, the sinks closed with the error summary."""
    def control(model, data):
        if data.time > 2.0:
            data.qvel[0] = math.nan

    built = fleet_plant.FleetPlant.__init__

    def armed(self, *args, **kwargs):  # once the scene is compiled and settled
        built(self, *args, **kwargs)
        mujoco.set_mjcb_control(control)

    monkeypatch.setattr(fleet_plant.FleetPlant, "__init__", armed)
    sink = Blocks()
    try:
        result = run_fleet(apart(5.0), [sink])
    finally:
        mujoco.set_mjcb_control(None)
    s = result.summary
    assert s["status"] == "error" and "mjWARN_BADQ" in s["error"]
    assert sink.closed[0]["status"] == "error"
    for robot in result.robots.values():
        assert 90 < robot.trace.n < 110 and robot.trace.events[-1].kind == "error"
