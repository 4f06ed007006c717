"""``--unset KEY``: remove a key a scenario file sets, in order with ``--set``."""

from __future__ import annotations

import pytest

from twin.cli import main
from twin.errors import ScenarioError
from twin.paths import REPO_ROOT
from twin.scenario import apply_overrides, parse_overrides, read_toml
from twin.scenario.overrides import UNSET, unset_item

LAB_NOISY = REPO_ROOT / "scenarios" / "lab_noisy.toml"


def test_unset_removes_the_key_and_order_decides():
    raw = {"controller": {"delta": 0.5, "kappa": 0.1, "params": {"a": 1.0, "b": 2.0}}}
    items = ["controller.kappa=0.2", unset_item("controller.kappa"), unset_item("controller.delta"),
             "controller.delta=0.4", unset_item("controller.params.a")]
    overrides = parse_overrides(items)
    assert overrides["controller.kappa"] is UNSET
    merged = apply_overrides(raw, overrides)
    assert merged["controller"] == {"delta": 0.4, "params": {"b": 2.0}}
    assert raw["controller"]["kappa"] == 0.1  # the file's dict is never changed
    assert apply_overrides(raw, parse_overrides([unset_item("controller.params")])) == {
        "controller": {"delta": 0.5, "kappa": 0.1}}


def test_unsetting_an_absent_key_is_nothing_and_an_unknown_key_is_an_error():
    assert apply_overrides({}, parse_overrides([unset_item("controller.delta")])) == {}
    with pytest.raises(ScenarioError, match="controller.deltaa.*unknown key"):
        apply_overrides({}, parse_overrides([unset_item("controller.deltaa")]))
    with pytest.raises(ScenarioError, match="--unset.*dotted key alone"):
        parse_overrides([unset_item("controller.delta=1")])


def test_a_user_law_runs_on_the_blf_lab_scenario_once_delta_and_kappa_are_unset(
        tmp_path, monkeypatch, capsys):
    assert "delta" in read_toml(LAB_NOISY)["controller"]
    monkeypatch.syspath_prepend(str(REPO_ROOT / "examples" / "laws"))
    base = [str(LAB_NOISY), "--set", "controller.law=range_only_washout:RangeOnlyWashout",
            "--set", "duration_s=0.5", "--no-expect", "--no-record", "--quiet"]
    assert main(["run", *base, "--out", str(tmp_path / "refused")]) == 2
    assert "controller.delta" in capsys.readouterr().err
    assert not (tmp_path / "refused").exists()  # refused before anything was written
    assert main(["run", *base, "--unset", "controller.delta", "--unset", "controller.kappa",
                 "--out", str(tmp_path / "run")]) == 0
    written = read_toml(tmp_path / "run" / "scenario.toml")["controller"]
    assert written["law"] == "range_only_washout:RangeOnlyWashout"
    assert "delta" not in written and "kappa" not in written


def test_dryrun_hands_the_same_items_to_its_twin_serve_in_order():
    import argparse

    from twin.cli.common import add_override_arguments
    from twin.standin.dryrun import override_argv

    parser = argparse.ArgumentParser()
    add_override_arguments(parser)
    given = ["--set", "controller.law=m:f", "--unset", "controller.delta", "--set",
             "controller.delta=0.3", "--unset", "controller.kappa"]
    items = parser.parse_args(given).overrides
    assert override_argv(items) == given
    assert parser.parse_args(override_argv(items)).overrides == items
