"""Bounds on every value that sets time, memory or work, and the smaller input cases of issue 17:
each refused before any work starts, with the key, the value and the rule (exit 2)."""

from __future__ import annotations

import time

import pytest

from twin.cli import main
from twin.errors import BudgetError, ScenarioError, ScenarioFileError
from twin.scenario import load_scenario
from twin.scenario.bounds import MAX_PHYSICS_STEPS
from twin.scenario.fields import folder_name

from .conftest import PAPER_MULTI


@pytest.mark.parametrize(
    ("override", "key", "words"),
    [
        ("link.latency_s=1e9", "link.latency_s", "<= 10 s"),
        ("mocap.latency_s=1e9", "mocap.latency_s", "<= 10 s"),
        ("duration_s=1e12", "duration_s", "one day"),
        ("physics.timestep_s=1e-10", "physics.timestep_s", ">= 1e-06 s"),
        ("physics.timestep_s=1e-7", "physics.timestep_s", ">= 1e-06 s"),
        ("mocap.rate_hz=1e7", "mocap.rate_hz", "<= 10000 Hz"),
        ("controller.stale_after_s=1e300", "controller.stale_after_s", "<= 60 s"),
        ("mocap.dropout_burst_s=1e5", "mocap.dropout_burst_s", "<= 60 s"),
        ("mocap.blackouts_s=[[1.0, 200.0]]", "mocap.blackouts_s[0]", "duration_s = 150 s"),
    ],
)
def test_costly_values_are_refused_at_once(override, key, words):
    start = time.perf_counter()
    with pytest.raises(ScenarioError) as info:
        load_scenario(PAPER_MULTI, [override])
    assert info.value.key == key and words in info.value.rule
    assert time.perf_counter() - start < 5.0  # refused by arithmetic, not by trying


def test_the_step_budget_is_an_arithmetic_estimate():
    # 86400 s at 0.1 ms: 8.6e8 steps, each value within its own limit
    with pytest.raises(BudgetError) as info:
        load_scenario(PAPER_MULTI, ["duration_s=86400", "physics.timestep_s=0.0001"])
    assert info.value.key == "physics.timestep_s"
    assert "8.64e+08 physics steps" in info.value.rule
    assert f"{MAX_PHYSICS_STEPS:.3g}" in info.value.rule


def test_the_memory_budget_is_an_arithmetic_estimate():
    with pytest.raises(BudgetError) as info:
        load_scenario(PAPER_MULTI, ["duration_s=86400", "mocap.rate_hz=10000",
                                    "physics.timestep_s=0.0005", "controller.rate_hz=50"])
    assert info.value.key == "duration_s" and "GB" in info.value.rule


def test_shipped_values_are_within_every_bound():
    scenario = load_scenario(PAPER_MULTI, ["duration_s=3600"])  # an hour-long lab session
    assert scenario.duration_s == 3600


def test_set_expect_key_is_an_expectation():
    scenario = load_scenario(PAPER_MULTI, ["expect.safe=true", "expect.aux_entries={min = 1}"])
    rules = {e.field for e in scenario.expect}
    assert {"safe", "aux_entries"} <= rules
    dotted = load_scenario(PAPER_MULTI, ["expect.certificate.certified=true"])
    assert "certificate.certified" in {e.field for e in dotted.expect}


def test_non_utf8_scenario_file_is_a_file_error(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b'name = "caf\xe9"\nduration_s = 1.0\n')
    with pytest.raises(ScenarioFileError, match="not UTF-8"):
        load_scenario(path)


def test_non_utf8_set_value_is_refused_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    bad = "name=" + b"\xff".decode("utf-8", "surrogateescape")  # what argv gives for $'\xff'
    assert main(["run", str(PAPER_MULTI), "--set", bad, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["twin: error: name = '\\udcff': must be valid UTF-8 text"]
    assert not out.exists()  # no partial scenario.toml


@pytest.mark.parametrize("name", ["..", ".", "../../X", "/abs/path", "a\nb", "", "  "])
def test_names_cannot_escape_the_output_root(name):
    with pytest.raises(ScenarioError) as info:
        folder_name("name", name)
    assert info.value.key == "name"
    with pytest.raises(ScenarioError):
        load_scenario(PAPER_MULTI, {"name": name})


def test_a_folder_as_scenario_is_one_line(tmp_path, capsys):
    assert main(["run", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot read" in err[0]
