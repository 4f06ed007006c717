"""The fleet scenario (``[[robots]]``, ``[fleet]``; docs/fleet.md "Scenario" and "Seeds"): each
member validated as one robot with its key prefixed, the generator form, seeds, the round trip,
overrides and sweep axes, and one-robot scenarios unchanged."""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
import tomllib

from twin.errors import BudgetError, ScenarioError
from twin.paths import SCENARIOS_DIR
from twin.scenario import Scenario, load_scenario, scenario_to_dict, validate
from twin.scenario.overrides import apply_in_place

TWO = SCENARIOS_DIR / "fleet_two.toml"
THREE = SCENARIOS_DIR / "fleet_three.toml"
SINGLE = sorted(p for p in SCENARIOS_DIR.glob("*.toml") if not p.stem.startswith("fleet_"))


def raw(path: Path) -> dict[str, Any]:
    return tomllib.loads(path.read_text())


def changed(path: Path, change: Callable[[dict[str, Any]], object]) -> dict[str, Any]:
    out = copy.deepcopy(raw(path))
    change(out)
    return out


def expected_seed(seed: int, index: int) -> int:
    """docs/fleet.md "Seeds", written out here independently of ``streams.member_seed``."""
    state = np.random.SeedSequence([seed, index]).generate_state(1, dtype=np.uint64)
    return int(state[0]) % 2**63


def sourceless(s: Scenario) -> Scenario:
    """``s`` with every ``source`` (the file it was read from) blanked, members' too."""
    members = tuple(dataclasses.replace(m, scenario=sourceless(m.scenario))
                    for m in (s.fleet.members if s.fleet else ()))
    fleet = dataclasses.replace(s.fleet, members=members) if s.fleet else None
    return dataclasses.replace(s, source="", fleet=fleet)


def nine_robots(r: dict[str, Any]) -> None:
    r["robots"] = [{"name": f"k{i}", "range_m": 1.3, "angle_deg": 40.0 * i, "bearing_deg": 90.0}
                   for i in range(9)]


# ---------------------------------------------------------------- the shipped fleet scenarios

def test_fleet_two_holds_two_robots_180_deg_apart_on_the_paper_setting():
    s = load_scenario(TWO)
    paper = load_scenario(SCENARIOS_DIR / "paper_single_entry.toml")
    assert s.fleet is not None and s.fleet.names == ("khepera1", "khepera2")
    a, b = (m.scenario for m in s.fleet.members)
    assert (a.robot.x_m, a.robot.y_m) == (paper.robot.x_m, paper.robot.y_m)
    assert (b.robot.x_m, b.robot.y_m) == (-paper.robot.x_m, -paper.robot.y_m)
    angle = math.degrees(b.initial_los_rad - a.initial_los_rad) % 360.0
    assert angle == pytest.approx(180.0)
    for m in (a, b):
        assert m.circles == paper.circles and m.controller == paper.controller
        assert math.degrees(m.initial_bearing_rad) == pytest.approx(38.0)
        assert m.duration_s == 60.0 and m.fleet is None
    assert s.robot == a.robot and s.controller == a.controller  # the first member's on top
    assert s.seed == 1 and s.fleet.contact_distance_m == 0.14 and not s.fleet.neighbour_ranges


def test_fleet_three_generates_khepera1_to_3_on_one_circle():
    s = load_scenario(THREE)
    assert s.fleet.names == ("khepera1", "khepera2", "khepera3")
    for i, m in enumerate(s.fleet.members):
        r = m.scenario
        assert r.initial_range_m == pytest.approx(1.3)
        assert math.degrees(math.atan2(r.robot.y_m, r.robot.x_m)) % 360 == pytest.approx(120 * i)
        assert math.degrees(r.initial_bearing_rad) == pytest.approx(38.0)


def test_generator_default_spacing_and_bearing_and_the_heading_form():
    base = changed(THREE, lambda r: r["fleet"].update(count=4, angle_deg=10.0))
    del base["fleet"]["bearing_deg"]
    s = validate(base)
    angles = [math.degrees(math.atan2(m.scenario.robot.y_m, m.scenario.robot.x_m)) % 360
              for m in s.fleet.members]
    assert angles == pytest.approx([10.0, 100.0, 190.0, 280.0])
    assert all(math.degrees(m.scenario.initial_bearing_rad) == pytest.approx(90.0)
               for m in s.fleet.members)
    base["fleet"]["heading_deg"] = 45.0
    headings = {round(math.degrees(m.scenario.robot.heading_rad), 9)
                for m in validate(base).fleet.members}
    assert headings == {45.0}


def test_member_overrides_merge_over_the_base_sections():
    def two_laws(r: dict[str, Any]) -> None:
        r["robots"][1]["controller"] = {"law": "cao", "rate_hz": 25.0}
        r["robots"][1]["link"] = {"latency_s": 0.03}
        r["robots"][1]["robot_model"] = {"wheel_radius_m": 0.0215}
        r["robots"][1]["speed_mps"] = 0.5

    a, b = (m.scenario for m in validate(changed(TWO, two_laws)).fleet.members)
    assert (a.controller.law, b.controller.law) == ("blf", "cao")
    assert b.controller.kappa == 0.05 and b.controller.rate_hz == 25.0  # the rest: the base's
    assert (a.link.latency_s, b.link.latency_s) == (0.010, 0.03)
    assert b.robot_model.wheel_radius_m == 0.0215 and a.robot_model.wheel_radius_m == 0.021
    assert (a.robot.speed_mps, b.robot.speed_mps) == (0.6, 0.5)


def test_a_member_position_form_replaces_the_base_form():
    def base_cartesian(r: dict[str, Any]) -> None:
        r["robot"].update(x_m=0.0, y_m=2.0, heading_deg=10.0)
        r["robots"][1] = {"name": "polar", "range_m": 1.5, "angle_deg": 90.0}

    a, b = (m.scenario for m in validate(changed(TWO, base_cartesian)).fleet.members)
    assert (a.robot.x_m, a.robot.y_m) == (1.0, 0.8)
    assert (b.robot.x_m, b.robot.y_m) == pytest.approx((0.0, 1.5))
    assert math.degrees(b.robot.heading_rad) == pytest.approx(10.0)  # direction: the base's


# ---------------------------------------------------------------- seeds

def test_derived_seeds_follow_the_documented_formula_and_differ():
    s = load_scenario(THREE)
    seeds = [m.scenario.seed for m in s.fleet.members]
    assert seeds == [expected_seed(1, i) for i in range(3)]
    assert len(set(seeds)) == 3 and s.seed == 1
    again = load_scenario(THREE)
    assert [m.scenario.seed for m in again.fleet.members] == seeds
    other = load_scenario(THREE, ["seed=2"])
    assert not set(m.scenario.seed for m in other.fleet.members) & set(seeds)


def test_a_members_own_seed_is_kept_and_the_others_stay_derived():
    s = validate(changed(TWO, lambda r: r["robots"][1].update(seed=7)))
    assert [m.scenario.seed for m in s.fleet.members] == [expected_seed(1, 0), 7]


def test_replace_seed_moves_the_derived_member_seeds():
    s = load_scenario(TWO).replace(seed=5)
    assert [m.scenario.seed for m in s.fleet.members] == [expected_seed(5, i) for i in range(2)]


# ---------------------------------------------------------------- round trip, one robot unchanged

@pytest.mark.parametrize("scenario", [
    lambda: load_scenario(TWO),
    lambda: load_scenario(THREE, ["fleet.spacing_deg=100"]),
    lambda: load_scenario(TWO, ["robots.1.range_m=1.5", "robots.0.controller.law=cao",
                                "robots.1.seed=9", "fleet.neighbour_ranges=true"]),
], ids=["two", "generator", "overridden"])
def test_the_resolved_fleet_round_trips_through_toml(scenario, tmp_path):
    s = scenario()
    path = tmp_path / "scenario.toml"
    path.write_text(tomli_w.dumps(scenario_to_dict(s)))
    again = load_scenario(path)
    assert sourceless(again) == sourceless(s)
    assert again.fleet.names == s.fleet.names and again.source == str(path)
    assert scenario_to_dict(again) == scenario_to_dict(s)
    assert "robots" in s.resolved or "count" in s.resolved["fleet"]


@pytest.mark.parametrize("path", SINGLE, ids=lambda p: p.name)
def test_one_robot_scenarios_have_no_fleet(path):
    s = load_scenario(path)
    assert s.fleet is None
    assert "robots" not in s.resolved and "fleet" not in s.resolved


# ---------------------------------------------------------------- overrides and sweep axes

def test_set_fleet_count_and_spacing():
    four = load_scenario(THREE, ["fleet.count=4"])
    assert four.fleet.names == ("khepera1", "khepera2", "khepera3", "khepera4")
    xs = [round(m.scenario.robot.x_m, 9) for m in four.fleet.members]
    assert xs == pytest.approx([1.3, 0.0, -1.3, 0.0])  # the spacing follows the count
    sixty = load_scenario(THREE, ["fleet.spacing_deg=60"])
    angles = [math.degrees(math.atan2(m.scenario.robot.y_m, m.scenario.robot.x_m))
              for m in sixty.fleet.members]
    assert angles == pytest.approx([0.0, 60.0, 120.0])


def test_set_a_members_keys():
    s = load_scenario(TWO, ["robots.1.range_m=1.5", "robots.0.controller.law=cao"])
    a, b = (m.scenario for m in s.fleet.members)
    assert b.initial_range_m == pytest.approx(1.5)
    angle = math.degrees(math.atan2(b.robot.y_m, b.robot.x_m))
    assert angle == pytest.approx(math.degrees(math.atan2(-0.8, -1.0)))  # its angle is kept
    assert (a.controller.law, b.controller.law) == ("cao", "blf")
    assert raw(TWO)["robots"][1] == {"name": "khepera2", "x_m": -1.0, "y_m": -0.8,
                                     "bearing_deg": 38.0}  # the file is untouched


def test_replace_works_as_set_does():
    s = load_scenario(TWO)
    r = s.replace({"robots.1.range_m": 1.5, "robots.0.controller.law": "cao"})
    assert r == load_scenario(TWO, ["robots.1.range_m=1.5", "robots.0.controller.law=cao"])
    assert s.fleet.members[1].scenario.initial_range_m == pytest.approx(math.hypot(1.0, 0.8))
    g = load_scenario(THREE).replace({"fleet.count": 2, "fleet.heading_deg": 0.0})
    assert g.fleet.names == ("khepera1", "khepera2")
    assert {m.scenario.robot.heading_rad for m in g.fleet.members} == {0.0}


def test_unset_a_members_key():
    s = load_scenario(TWO, ["robots.1.seed=7", "unset:robots.1.seed"])
    assert s.fleet.members[1].scenario.seed == expected_seed(1, 1)


@pytest.mark.parametrize(("item", "key", "words"), [
    ("robots.2.range_m=1.5", "robots.2", "index out of range: the scenario has 2 robots"),
    ("robots.one.range_m=1.5", "robots.one.range_m", "robots.<index>.<key>"),
    ("robots.0.mocap.rate_hz=50", "robots.0.mocap", "shared by every robot"),
    ("robots.0.colour=1", "robots.0.colour", "unknown key; a robot of [[robots]] has"),
    ("robots.0.controller.gain=1", "robots.0.controller.gain", "unknown key; [controller]"),
    ("fleet.size=3", "fleet.size", "unknown key; [fleet] has"),
])
def test_bad_member_overrides_name_key_value_and_rule(item, key, words):
    with pytest.raises(ScenarioError) as caught:
        load_scenario(TWO, [item])
    assert caught.value.key == key and words in caught.value.rule
    assert str(caught.value).startswith(f"{key} = ")


def test_member_override_on_the_generator_form_says_why():
    with pytest.raises(ScenarioError, match="fleet.count generates its robots"):
        load_scenario(THREE, ["robots.0.range_m=1.5"])


def test_apply_in_place_copies_the_robots_array_it_changes():
    """A sweep's check shares one base between its runs (``_copy_touched`` copies tables only):
    a member override must not change the shared array."""
    base = raw(TWO)
    before = copy.deepcopy(base)
    apply_in_place(dict(base), {"robots.1.range_m": 1.5, "robots.0.controller.law": "cao"})
    assert base == before


def test_fleet_count_spacing_and_member_keys_as_sweep_axes(tmp_path):
    from twin.sweeps.expand import check_runs, expand
    from twin.sweeps.parse import load_sweep

    generator = tmp_path / "count.toml"
    generator.write_text(f'base = "{THREE}"\n[grid]\n"fleet.count" = [2, 3, 4]\n'
                         '"fleet.spacing_deg" = [60.0, 90.0]\n')
    spec = load_sweep(generator)
    runs = expand(spec)
    assert check_runs(spec, runs).fleet is not None
    counts = [len(load_scenario(r.base, dict(r.overrides)).fleet.members) for r in runs]
    assert counts == [2, 2, 3, 3, 4, 4]
    members = tmp_path / "members.toml"
    members.write_text(f'base = "{TWO}"\n[grid]\n"robots.1.range_m" = [1.5, 2.0]\n'
                       '"robots.0.controller.law" = ["blf", "cao"]\n')
    spec = load_sweep(members)
    runs = expand(spec)
    check_runs(spec, runs)
    got = [(round(s.fleet.members[1].scenario.initial_range_m, 9), s.controller.law)
           for s in (load_scenario(r.base, dict(r.overrides)) for r in runs)]
    assert got == [(1.5, "blf"), (1.5, "cao"), (2.0, "blf"), (2.0, "cao")]


def test_a_bad_sweep_axis_fails_before_any_run(tmp_path):
    from twin.sweeps.expand import check_runs, expand
    from twin.sweeps.parse import load_sweep

    path = tmp_path / "bad.toml"
    path.write_text(f'base = "{THREE}"\n[grid]\n"fleet.count" = [3, 9]\n')
    spec = load_sweep(path)
    with pytest.raises(ScenarioError) as caught:
        check_runs(spec, expand(spec))
    assert caught.value.key == "grid.fleet.count" and caught.value.value == 9


# ---------------------------------------------------------------- every error: key, value, rule

ERRORS = [
    ("shared section per member", TWO, lambda r: r["robots"][1].update(target={"x_m": 1.0}),
     "robots[1].target", {"x_m": 1.0}, "shared by every robot"),
    ("shared key per member", TWO, lambda r: r["robots"][0].update(duration_s=5.0),
     "robots[0].duration_s", 5.0, "shared by every robot"),
    ("unknown member key", TWO, lambda r: r["robots"][1].update(colour="red"),
     "robots[1].colour", "red", "unknown key; a robot of [[robots]] has: name, seed, x_m"),
    ("bad name", TWO, lambda r: r["robots"][1].update(name="khepera 2"),
     "robots[1].name", "khepera 2", "[A-Za-z][A-Za-z0-9_-]*"),
    ("digit first", TWO, lambda r: r["robots"][1].update(name="2khepera"),
     "robots[1].name", "2khepera", "[A-Za-z][A-Za-z0-9_-]*"),
    ("double underscore", TWO, lambda r: r["robots"][1].update(name="a__b"),
     "robots[1].name", "a__b", 'without "__"'),
    ("duplicate name", TWO, lambda r: r["robots"][1].update(name="khepera1"),
     "robots[1].name", "khepera1", "robots[0]'s name too; names must be unique"),
    ("target name", TWO, lambda r: r["robots"][0].update(name="target"),
     "robots[0].name", "target", "the moving target's QTM body"),
    ("no name", TWO, lambda r: r["robots"][0].pop("name"),
     "robots[0].name", None, "is required"),
    ("one member", TWO, lambda r: r["robots"].pop(),
     "robots", 1, "at least 2 robots"),
    ("nine members", TWO, nine_robots,
     "robots", 9, "at most 8 robots"),
    ("robots not an array", TWO, lambda r: r.update(robots={"name": "a"}),
     "robots", {"name": "a"}, "array of tables"),
    ("count one", THREE, lambda r: r["fleet"].update(count=1),
     "fleet.count", 1, "one robot: drop [fleet]"),
    ("count nine", THREE, lambda r: r["fleet"].update(count=9),
     "fleet.count", 9, "at most 8 robots"),
    ("count zero", THREE, lambda r: r["fleet"].update(count=0),
     "fleet.count", 0, "at least 2 robots"),
    ("count not an integer", THREE, lambda r: r["fleet"].update(count=2.5),
     "fleet.count", 2.5, "must be an integer"),
    ("count and robots", TWO, lambda r: r["fleet"].update(count=2),
     "fleet.count", 2, "either [[robots]] or fleet.count, not both"),
    ("generator key with robots", TWO, lambda r: r["fleet"].update(spacing_deg=30.0),
     "fleet.spacing_deg", 30.0, "generator form"),
    ("fleet without robots or count", THREE, lambda r: r["fleet"].pop("count"),
     "fleet.count", None, "is required without [[robots]]"),
    ("generator without range", THREE, lambda r: r["fleet"].pop("range_m"),
     "fleet.range_m", None, "is required with fleet.count"),
    ("generator with both directions", THREE, lambda r: r["fleet"].update(heading_deg=0.0),
     "fleet.direction", {"bearing_deg": 38.0, "heading_deg": 0.0}, "at most one of"),
    ("unknown fleet key", TWO, lambda r: r["fleet"].update(size=2),
     "fleet.size", 2, "unknown key; [fleet] has: neighbour_ranges"),
    ("contact distance zero", TWO, lambda r: r["fleet"].update(contact_distance_m=0.0),
     "fleet.contact_distance_m", 0.0, "must be > 0"),
    ("neighbour_ranges not a bool", TWO, lambda r: r["fleet"].update(neighbour_ranges=1),
     "fleet.neighbour_ranges", 1, "must be a bool"),
    ("start in contact", TWO, lambda r: r["robots"][1].update(x_m=1.1, y_m=0.8),
     "robots[1]", {"name": "khepera2", "distance_m": 0.1},
     "starts 0.1 m from robots[0] ('khepera1'), closer than fleet.contact_distance_m = 0.14 m"),
    ("generated in contact", THREE, lambda r: r["fleet"].update(spacing_deg=5.0),
     "fleet.spacing_deg", 5.0, "khepera1 and khepera2 would start 0.1134 m apart"),
    ("ideal", TWO, lambda r: r.update(ideal=True),
     "ideal", True, "not yet with several robots"),
    ("ablation", TWO, lambda r: r.update(ablation={"mode": "rate_noise_only"}),
     "ablation.mode", "rate_noise_only", "not yet with several robots"),
    ("member ablation", TWO, lambda r: r["robots"][0].update(ablation={"mode": "none"}),
     "robots[0].ablation", {"mode": "none"}, "not yet with several robots"),
    ("member section rule", TWO, lambda r: r["robots"][1].update(controller={"kappa": -1.0}),
     "robots[1].controller.kappa", -1.0, "must be > 0"),
    ("member robot key", TWO, lambda r: r["robots"][1].update(speed_mps=2.0),
     "robots[1].speed_mps", 2.0, "wheel limit"),
    ("member inside r_s", TWO, lambda r: r["robots"][1].update(x_m=0.1, y_m=0.1),
     "robots[1]", {"range_m": 0.141421}, "inside the safety circle"),
    ("member two position forms", TWO, lambda r: r["robots"][0].update(range_m=1.0),
     "robots[0].position", {"x_m": 1.0, "y_m": 0.8, "range_m": 1.0}, "exactly one of"),
    ("member seed", TWO, lambda r: r["robots"][0].update(seed=-1),
     "robots[0].seed", -1, "[0, 2^63)"),
    ("member section not a table", TWO, lambda r: r["robots"][0].update(link=0.01),
     "robots[0].link", 0.01, "must be a table"),
    ("member estimator", TWO, lambda r: r["robots"][1].update(estimator={"kind": "magic"}),
     "robots[1].estimator.kind", "magic", "must be"),
    ("generated inside r_s", THREE, lambda r: r["fleet"].update(range_m=0.3),
     "fleet.range_m", {"range_m": 0.3}, "inside the safety circle"),
    ("shared rule keeps its key", TWO, lambda r: r.update(duration_s=-1.0),
     "duration_s", -1.0, "must be > 0"),
]


@pytest.mark.parametrize(("path", "change", "key", "value", "words"),
                         [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_every_fleet_error_names_key_value_and_rule(path, change, key, value, words):
    with pytest.raises(ScenarioError) as caught:
        validate(changed(path, change))
    error = caught.value
    assert (error.key, error.value) == (key, value)
    assert words in error.rule
    assert str(error) == f"{key} = {value!r}: {error.rule}"


def test_the_cost_counts_every_robot():
    """150 s at 1 us: 1.5e8 steps pass for one robot, 3e8 robot-steps for two do not."""
    def fine_steps(r: dict[str, Any]) -> None:
        r.update(duration_s=150.0, physics={"timestep_s": 1e-6})

    slow = changed(TWO, fine_steps)
    one = copy.deepcopy(slow)
    one["robot"].update(one.pop("robots")[0])
    del one["robot"]["name"], one["fleet"]
    assert validate(one).fleet is None
    with pytest.raises(BudgetError) as caught:
        validate(slow)
    assert caught.value.key == "physics.timestep_s" and caught.value.value == 1e-6
    assert "2 robots x duration_s / physics.timestep_s" in caught.value.rule
    assert "3e+08 robot-steps" in caught.value.rule


def test_a_shipped_fleet_error_exits_2_with_one_line(capsys):
    from twin.cli import main

    code = main(["check", str(TWO), "--set", "robots.1.name=target"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == ["twin: error: robots[1].name = 'target': is the moving target's QTM body "
                   "name; choose another"]


def test_every_member_sees_the_fleets_random_walk_target():
    """The shared streams come from the top seed (docs/fleet.md): ``target_path`` of each
    member's own scenario is the fleet's walk, although the members' seeds differ."""
    from twin.scenario.target_motion import target_path

    walk = {"motion": "random_walk", "speed_mps": 0.1, "heading_deg": 0.0,
            "turn_rate_max_radps": 0.5, "turn_interval_s": 1.0}
    s = validate(changed(TWO, lambda r: r["target"].update(walk)))
    times = np.linspace(0.0, 60.0, 7)
    fleet_walk = target_path(s).positions(times)
    assert np.ptp(fleet_walk[:, 0]) > 0.1  # it moves
    for m in s.fleet.members:
        assert m.scenario.seed != s.seed and m.scenario.target_seed == s.seed
        np.testing.assert_array_equal(target_path(m.scenario).positions(times), fleet_walk)
    one = load_scenario(SCENARIOS_DIR / "paper_single_entry.toml")
    assert one.target_seed is None


def test_a_zero_spacing_is_the_users_and_is_refused_as_contact():
    with pytest.raises(ScenarioError) as caught:
        validate(changed(THREE, lambda r: r["fleet"].update(spacing_deg=0.0)))
    assert (caught.value.key, caught.value.value) == ("fleet.spacing_deg", 0.0)
    assert "would start 0 m apart" in caught.value.rule
