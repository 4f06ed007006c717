"""The command line on a fleet scenario: ``twin check`` certifies no fleet and says why."""

from __future__ import annotations

import json

from twin.cli import EXIT_FAILED, main


def test_check_gives_each_robot_its_certificate_and_the_fleet_none(capsys):
    assert main(["check", "scenarios/fleet_two.toml"]) == EXIT_FAILED
    out = capsys.readouterr().out
    assert out.count("as if alone:") == 2 and out.count("CERTIFIED") >= 3
    assert "robot khepera1" in out and "robot khepera2" in out
    assert "2 robots: NOT CERTIFIED as a fleet" in out and "push each other" in out


def test_check_json_is_one_object_with_every_robot(capsys):
    assert main(["check", "scenarios/fleet_three.toml", "--json"]) == EXIT_FAILED
    out = json.loads(capsys.readouterr().out)
    assert out["certified"] is False and out["reasons"]
    assert sorted(out["robots"]) == ["khepera1", "khepera2", "khepera3"]
    assert all("certified" in cert for cert in out["robots"].values())
