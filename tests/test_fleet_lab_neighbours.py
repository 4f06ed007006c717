"""A fleet's shared measurement in the lab path (``[fleet] neighbour_ranges``): each robot's law
reads the other's distance and range, from the one QTM stream, in virtual time."""

from __future__ import annotations

import dataclasses
import json
import math

from tests.fleet_lab_support import fleet_scenario
from twin.clock import VirtualClock
from twin.law import Measurement
from twin.scenario import FleetConfig, FleetMember
from twin.standin.dryrun import DryRunOptions
from twin.standin.fleet_dryrun import fleet_in_process

SEEN: list[Measurement] = []
LAW = "tests.test_fleet_lab_neighbours:circling_law"


def circling_law(m: Measurement) -> float:
    """A clockwise circle of 1 m radius; keeps what it was given."""
    SEEN.append(m)
    return -m.speed_mps / 1.0


def test_each_robots_law_reads_the_other_from_the_lab_stream(tmp_path):
    SEEN.clear()
    law = {"controller.law": LAW, "controller.delta": None, "controller.kappa": None}
    scenario = fleet_scenario({"duration_s": 1.0}, moving=False)
    members = tuple(FleetMember(m.name, m.scenario.replace(law)) for m in scenario.fleet.members)
    shared = dataclasses.replace(members[0].scenario,
                                 fleet=FleetConfig(members, neighbour_ranges=True))
    options = DryRunOptions("fleet", (), record=False, target_body=None)
    summary = fleet_in_process(shared, options, tmp_path, VirtualClock())
    assert summary["status"] == "ok", summary["error"]
    names = {m.neighbours[0].name for m in SEEN if m.neighbours}
    assert names == {"kha", "khb"}  # each robot's law saw the other one
    late = [m for m in SEEN if m.neighbours and math.isfinite(m.neighbours[0].distance_m)]
    assert late, "no tick saw a measured neighbour"
    truth_lines = (tmp_path / "fleet.csv").read_text().splitlines()[1:]
    measured = [float(line.split(",")[2]) for line in truth_lines]
    distances = [m.neighbours[0].distance_m for m in late]
    assert min(measured) - 0.05 < min(distances) and max(distances) < max(measured) + 0.05
    assert all(math.isfinite(m.neighbours[0].range_m) for m in late[5:])
    json.dumps(summary, default=str)  # the summary stays JSON


def test_a_recorded_fleet_lab_run_writes_one_recording_that_inspect_calls_whole(tmp_path, capsys):
    """``twin lab`` of a fleet records as ``twin run`` does: one run.rrd and one run.mcap with a
    tree per robot, fleet.csv in the offline format, and ``twin inspect`` calls it whole."""
    from twin.cli import main
    from twin.recording.run_folder import prepare_run_dir

    scenario = fleet_scenario({"duration_s": 2.0})
    out = prepare_run_dir(scenario, tmp_path / "run")  # scenario.toml, as twin dryrun does
    options = DryRunOptions("fleet", (), record=True, target_body="target")
    summary = fleet_in_process(scenario, options, out, VirtualClock())
    assert summary["status"] == "ok" and not summary.get("sink_errors")
    assert (out / "run.rrd").is_file() and (out / "run.mcap").is_file()
    assert not (out / "robots" / "kha" / "run.rrd").exists()
    capsys.readouterr()
    assert main(["inspect", str(out)]) == 0, capsys.readouterr()
    out = capsys.readouterr().out
    assert "/robots/kha/" in out and "/robots/khb/" in out
