"""``--overrides FILE.toml`` keeps tables as tables and gives [controller.params] (issue 27,
item 11)."""

from __future__ import annotations

import argparse

from twin.cli.common import add_override_arguments, override_items
from twin.scenario import load_scenario

from .conftest import PAPER_MULTI
from .law_fixtures import write_law_package, write_scenario


def parse(argv):
    parser = argparse.ArgumentParser()
    add_override_arguments(parser)
    return parser.parse_args(argv).overrides


def test_an_expect_table_in_a_file_stays_a_bound(tmp_path):
    path = tmp_path / "o.toml"
    path.write_text('[expect]\nmin_range_m = { min = 0.45 }\n"certificate.certified" = true\n')
    items = parse(["--overrides", str(path)])
    assert items == ["expect.min_range_m={min = 0.45}", "expect.certificate.certified=true"]
    scenario = load_scenario(PAPER_MULTI, items)
    bound = next(e for e in scenario.expect if e.field == "min_range_m")
    assert bound.min == 0.45 and bound.max is None and bound.eq is None


def test_controller_params_come_from_a_file_and_set_wins(tmp_path, monkeypatch):
    folder = write_law_package(tmp_path)
    monkeypatch.syspath_prepend(str(folder))
    scenario_file = write_scenario(tmp_path, law="usrlaw:turn", params="a = 0.5\nb = 1.5")
    path = tmp_path / "p.toml"
    path.write_text("[controller.params]\na = 0.25\nb = 2.0\n")
    assert override_items(str(path)) == ["controller.params.a=0.25", "controller.params.b=2.0"]
    items = parse(["--overrides", str(path), "--set", "controller.params.b=3.0"])
    scenario = load_scenario(scenario_file, items)
    assert dict(scenario.controller.params) == {"a": 0.25, "b": 3.0}


def test_arrays_and_strings_round_trip(tmp_path):
    path = tmp_path / "o.toml"
    path.write_text('name = "x y"\n[controller]\ndirection = "ccw"\n')
    assert override_items(str(path)) == ['name="x y"', 'controller.direction="ccw"']
