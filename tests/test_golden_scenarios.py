"""The shipped scenarios give the numbers they gave before, field for field.

``tests/golden/<scenario>.json`` is each scenario's ``summary.json`` (less ``timing``) from the
commit before the move to ``twin/`` (bd3ef64). A change that alters a number a user relies on
fails here; a deliberate change regenerates the files and says why in its commit.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from twin.paths import SCENARIOS_DIR
from twin.scenario import load_scenario
from twin.sim.fleet import run_fleet
from twin.sim.loop import run_scenario

GOLDEN = Path(__file__).parent / "golden"
NAMES = sorted(path.stem for path in GOLDEN.glob("*.json"))
FLEET_NAMES = sorted(path.stem for path in (GOLDEN / "fleet").glob("*.json"))


def _differences(expected: object, actual: object, where: str = "") -> list[str]:
    if isinstance(expected, dict) and isinstance(actual, dict):
        out = []
        for key in expected:
            if key not in actual:
                out.append(f"{where}{key}: missing")
            else:
                out += _differences(expected[key], actual[key], f"{where}{key}.")
        return out
    return [] if expected == actual else [f"{where.rstrip('.')}: {expected!r} -> {actual!r}"]


def test_every_shipped_scenario_has_a_golden_summary():
    # fleet_*.toml (several robots, issue 25) run on the fleet loop: tests/golden/fleet/
    stems = sorted(path.stem for path in SCENARIOS_DIR.glob("*.toml"))
    assert stems == sorted(NAMES + FLEET_NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_a_shipped_scenario_gives_its_golden_summary(name):
    expected = json.loads((GOLDEN / f"{name}.json").read_text())
    summary = run_scenario(load_scenario(SCENARIOS_DIR / f"{name}.toml")).summary
    actual = json.loads(json.dumps(summary, default=float))
    actual.pop("timing")
    assert _differences(expected, actual) == []


def _without_timing(summary: dict) -> dict:
    summary = json.loads(json.dumps(summary, default=float))
    summary.pop("timing")
    for robot in summary["robots"].values():
        robot.pop("timing")
    return summary


@pytest.mark.parametrize("name", FLEET_NAMES)
def test_a_shipped_fleet_scenario_gives_its_golden_summary(name):
    """The fleet scenarios' summaries (every robot's and the pair figures) as first recorded
    with the fleet loop (issue 25)."""
    expected = json.loads((GOLDEN / "fleet" / f"{name}.json").read_text())
    actual = _without_timing(run_fleet(load_scenario(SCENARIOS_DIR / f"{name}.toml")).summary)
    assert _differences(expected, actual) == []
