"""Several robots through the lab path in virtual time: ``twin serve`` of a fleet (one QTM
stand-in streaming every robot's body and the moving target, one robot endpoint per robot)
driven through the stock ``qtm-rt`` client and the robot endpoints by the fleet lab runner
(one QTM connection, one controller loop per robot)."""

from __future__ import annotations

import asyncio
import csv
import json
import math
import xml.etree.ElementTree as ET

import pytest

from tests.fleet_lab_support import fleet_scenario
from tests.serve_support import start_serve, stream_6d
from twin.clock import VirtualClock, elapse
from twin.errors import ScenarioError
from twin.lab.fleet import FleetLabRunner, member_configs
from twin.lab.robot_client import RobotClient
from twin.lab.runner_config import RunnerConfig
from twin.lab.session import fleet_run_into
from twin.standin.dryrun import DryRunOptions
from twin.standin.fleet_dryrun import fleet_in_process, fleet_truth, truth_min_distance


def names_of(xml: str) -> list[str]:
    return [(n.text or "").strip() for n in ET.fromstring(xml).findall("*/Body/Name")]


def test_serve_streams_every_robot_and_the_target_with_an_endpoint_each():
    scenario = fleet_scenario()
    clock = VirtualClock()

    async def main():
        server, playing = await start_serve(scenario, clock)
        try:
            xml, got = await stream_6d(server.qtm_port, ["6d"], 0.2)
            versions = {}
            for name, port in server.robot_ports.items():
                robot = await RobotClient.connect("127.0.0.1", port, 2.0)
                versions[name] = await robot.version()
                await robot.close()
            return xml, got, versions, server.robot_ports
        finally:
            playing.cancel()
            await server.close()

    xml, got, versions, ports = clock.run(main())
    assert names_of(xml) == ["kha", "khb", "target"]
    assert set(versions) == {"kha", "khb"} and len(set(ports.values())) == 2
    assert got
    for packet in got:
        _, bodies = packet.get_6d()
        (a, _), (b, _), (h, _) = bodies
        assert (a.x, a.y) == pytest.approx((1000.0, 800.0), abs=3.0)  # robot a at its start
        assert (b.x, b.y) == pytest.approx((-1000.0, -800.0), abs=3.0)  # robot b at its own
        assert (h.x, h.y) == pytest.approx((0.0, 0.0), abs=3.0)


def run_fleet(tmp_path, scenario, record=False):
    options = DryRunOptions("fleet", (), record=record, target_body="target")
    clock = VirtualClock()
    summary = fleet_in_process(scenario, options, tmp_path, clock)
    return summary, json.loads((tmp_path / "twin" / "serve.json").read_text())


def test_two_robots_and_a_moving_target_run_through_the_lab_path(tmp_path):
    scenario = fleet_scenario({"duration_s": 3.0})
    summary, serve = run_fleet(tmp_path, scenario)
    assert summary["status"] == "ok", summary["error"]
    assert set(summary["robots"]) == {"kha", "khb"}
    for name in ("kha", "khb"):
        robot = summary["robots"][name]
        assert robot["status"] == "ok" and robot["ticks"] == 150  # 3 s at 50 Hz
        assert robot["lab"]["body"] == name and robot["lab"]["stop_sent"]
        folder = tmp_path / "robots" / name
        for file in ("trace.csv", "ticks.csv", "wheels.csv", "frames.csv",
                     "target_frames.csv", "summary.json"):
            assert (folder / file).is_file(), (name, file)
        assert serve["robots"][name]["wheel_commands"] >= 150
        truth = fleet_truth(tmp_path / "twin", ("kha", "khb"))[name]
        # the robot moved under its own commands, and the lab measured that robot
        assert math.dist((truth["x_m"][0], truth["y_m"][0]),
                         (truth["x_m"][-1], truth["y_m"][-1])) > 0.5
        with (folder / "trace.csv").open() as handle:
            last = list(csv.DictReader(handle))[-1]
        assert math.hypot(float(last["x_m"]) - truth["x_m"][-1],
                          float(last["y_m"]) - truth["y_m"][-1]) < 0.1
    assert serve["robots"]["kha"]["port"] != serve["robots"]["khb"]["port"]
    fleet = summary["fleet"]
    truth_min = truth_min_distance(fleet_truth(tmp_path / "twin", ("kha", "khb")))
    assert fleet["closest_pair"] == ["kha", "khb"]
    assert fleet["min_robot_distance_m"] == pytest.approx(truth_min, abs=0.01)
    assert fleet["touched"] is False
    rows = (tmp_path / "fleet.csv").read_text().splitlines()
    assert rows[0] == "t_ns,t_s,min_distance_m,distance_kha__khb_m" and len(rows) > 100


def test_a_geofence_trip_stops_that_robot_only(tmp_path):
    # robot b starts inside r_s + margin: its first tick trips its fence, a goes on
    scenario = fleet_scenario({"duration_s": 1.0}, moving=False,
                              b_overrides={"robot.x_m": -0.32, "robot.y_m": -0.256})
    summary, _ = run_fleet(tmp_path, scenario)
    a, b = summary["robots"]["kha"], summary["robots"]["khb"]
    assert b["status"] == "error" and b["lab"]["interlock"].startswith("geofence")
    assert b["ticks"] == 1 and b["lab"]["stop_sent"]
    assert a["status"] == "ok" and a["ticks"] == 50
    assert summary["status"] == "error" and "khb: geofence" in summary["error"]


def test_an_error_on_one_robot_stops_all(tmp_path):
    scenario = fleet_scenario({"duration_s": 3.0}, moving=False)
    clock = VirtualClock()

    async def main():
        server, serving = await start_serve(scenario, clock)
        base = RunnerConfig(qtm_port=server.qtm_port, reply_timeout_s=0.2)
        robots = {n: ("127.0.0.1", p) for n, p in server.robot_ports.items()}
        fleet = FleetLabRunner(scenario, member_configs(scenario, base, robots), clock)

        async def cut_b():
            await elapse(1.0)
            await server.sides[1].server.close()  # robot b's endpoint goes away mid-run

        cutting = asyncio.get_running_loop().create_task(cut_b())
        try:
            await fleet_run_into(fleet, tmp_path, False, [])
        finally:
            await cutting
            serving.cancel()
            await server.close()
        return fleet.summary

    summary = clock.run(main())
    a, b = summary["robots"]["kha"], summary["robots"]["khb"]
    assert b["status"] == "error" and b["lab"]["interlock"] is None
    assert a["status"] == "error" and "robot khb failed" in a["error"]
    assert 40 < a["ticks"] < 75 and a["lab"]["stop_sent"]  # stopped within a few ticks of b


def test_robot_names_are_checked_before_connecting():
    scenario = fleet_scenario(moving=False)
    base = RunnerConfig()
    both = {"kha": ("127.0.0.1", 1), "khb": ("127.0.0.1", 2)}
    configs = member_configs(scenario, base, both, {"khb": "khepera_b"})
    assert [(c.body, c.robot_port) for c in configs.values()] == [("kha", 1), ("khepera_b", 2)]
    with pytest.raises(ScenarioError, match="--robot.*khb.*has no endpoint"):
        member_configs(scenario, base, {"kha": ("127.0.0.1", 1)})
    with pytest.raises(ScenarioError, match="--robot.*khc.*is not a robot"):
        member_configs(scenario, base, {**both, "khc": ("127.0.0.1", 3)})
    with pytest.raises(ScenarioError, match="--body.*must name a QTM body of its own"):
        member_configs(scenario, base, both, {"khb": "kha"})


def lab_args(*argv: str):
    from twin.cli import build_parser

    return build_parser("lab").parse_args(["lab", "scenario.toml", "--qtm", "127.0.0.1:9",
                                           *argv])


def test_twin_lab_options_of_a_fleet_name_the_robot_and_the_rule():
    from twin.cli.lab import lab_configs

    scenario = fleet_scenario(moving=False)
    configs = lab_configs(lab_args("--robot", "kha=10.0.0.5", "--robot", "khb=10.0.0.6:4000",
                                   "--body", "khb=kh_b"), scenario)
    assert [(c.robot_host, c.robot_port, c.body, c.qtm_port) for c in configs.values()] == [
        ("10.0.0.5", 50000, "kha", 9), ("10.0.0.6", 4000, "kh_b", 9)]
    for argv, words in ((("--robot", "10.0.0.5"), "--robot.*NAME=HOST"),
                        (("--robot", "kha=a", "--robot", "kha=b"), "kha.*given twice"),
                        (("--robot", "kha=a", "--robot", "khb=b:99999"), "--robot khb"),
                        (("--robot", "kha=a"), "khb.*has no endpoint")):
        with pytest.raises(ScenarioError, match=words):
            lab_configs(lab_args(*argv), scenario)
    single = fleet_scenario(moving=False).fleet.members[0].scenario
    assert lab_configs(lab_args("--robot", "10.0.0.5:7"), single).robot_port == 7
    with pytest.raises(ScenarioError, match="--robot.*given twice"):
        lab_configs(lab_args("--robot", "a", "--robot", "b"), single)


def fleet_dryrun(tmp_path, moving: bool):
    from twin.standin.dryrun import run_dryrun

    scenario = fleet_scenario({"duration_s": 6.0}, moving=moving)
    options = DryRunOptions("fleet", (), record=False, schedule="scenario")
    return run_dryrun(scenario, options, tmp_path, clock=VirtualClock())


def test_a_fleet_dryrun_judges_each_robot_against_its_offline_run(tmp_path):
    """The issue's done-when in virtual time: two robots and a moving target, through the stock
    qtm-rt client and two robot endpoints, each robot judged against the offline fleet run."""
    from twin.standin.fleet_dryrun import format_fleet_report

    lab, report = fleet_dryrun(tmp_path, moving=True)
    assert report["pass"], format_fleet_report(report)
    assert set(report["robots"]) == {"kha", "khb"}
    assert {c["robot"] for c in report["checks"]} == {"kha", "khb", None}
    for name, robot in report["robots"].items():
        # the lab ranges to the stand-in's target body (its own noise stream), the offline run
        # to the plant's target measurement: a moving target's noise moves the closest approach
        # by millimetres (8.6 mm for khb's scenario alone), within the 2 cm tolerance
        assert abs(robot["closest_approach_delta_m"]) <= 0.02, name
        assert robot["figures"]["min_range_m"]["offline"] is not None
    distance = report["fleet"]["min_robot_distance_m"]
    assert abs(distance["twin_truth"] - distance["offline"]) <= 0.02
    assert abs(distance["lab_mocap"] - distance["twin_truth"]) < 0.01
    assert report["serve"]["robots"]["kha"]["wheel_commands"] >= 300
    for file in ("offline/summary.json", "dryrun.json", "summary.json", "fleet.csv",
                 "twin/robots/kha/truth.csv", "twin/robots/khb/truth.csv"):
        assert (tmp_path / file).is_file(), file
    assert lab["status"] == "ok"


def test_a_still_target_fleet_dryrun_is_the_offline_fleet_run(tmp_path):
    """With H still, the lab path adds nothing to either robot: on time to the nanosecond, each
    robot's closest approach agrees with the offline fleet run to the MoCap noise."""
    _, report = fleet_dryrun(tmp_path, moving=False)
    assert report["pass"]
    for name, robot in report["robots"].items():
        assert abs(robot["closest_approach_delta_m"]) <= 0.002, name
        timing = robot["lab_timing"]
        assert timing["skipped_ticks"] == 0 and timing["tick_late_max_s"] == 0.0


def test_a_virtual_fleet_run_is_deterministic(tmp_path):
    scenario = fleet_scenario({"duration_s": 2.0})
    runs = [run_fleet(tmp_path / name, scenario) for name in ("a", "b")]
    for summary, _serve in runs:
        summary["lab"].pop("robots"), summary["lab"].pop("qtm")  # the free ports differ
        for robot in summary["robots"].values():
            robot["lab"].pop("qtm"), robot["lab"].pop("robot")
    assert runs[0][0] == runs[1][0]
    for name in ("fleet.csv", "robots/kha/trace.csv", "robots/khb/frames.csv",
                 "twin/robots/khb/truth.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_the_pair_distance_check_allows_both_robots_deviations():
    from twin.standin.fleet_dryrun import fleet_compare

    scenario = fleet_scenario(moving=False)
    truth = {"kha": {"x_m": [1.0], "y_m": [0.0], "range_m": [1.0]},
             "khb": {"x_m": [-0.2], "y_m": [0.0], "range_m": [1.0]}}  # 1.2 m apart
    for offline_m, ok in ((1.17, True), (1.15, False)):  # 0.03 m and 0.05 m off, tolerance 0.02
        offline = {"fleet": {"min_robot_distance_m": offline_m}, "robots": {}}
        report = fleet_compare(scenario, {}, offline, truth, 0.02)
        check = report["fleet"]["check"]
        assert check["pass"] is ok and check["value"] == pytest.approx(1.2 - offline_m)
        assert "0.04 m (2 x 0.02 m)" in check["rule"]
        assert report["pass"] is False  # no lab summary: every robot's checks fail
