"""The six shipped scenarios give the numbers they gave before the layout change, field for field.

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
from twin.sim.loop import run_scenario

GOLDEN = Path(__file__).parent / "golden"
NAMES = sorted(path.stem for path in GOLDEN.glob("*.json"))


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
    # fleet_*.toml (several robots, issue 25) run on the fleet loop, not run_scenario's
    one_robot = (path.stem for path in SCENARIOS_DIR.glob("*.toml")
                 if not path.stem.startswith("fleet_"))
    assert sorted(one_robot) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_a_shipped_scenario_gives_its_golden_summary(name):
    expected = json.loads((GOLDEN / f"{name}.json").read_text())
    summary = run_scenario(load_scenario(SCENARIOS_DIR / f"{name}.toml")).summary
    actual = json.loads(json.dumps(summary, default=float))
    actual.pop("timing")
    assert _differences(expected, actual) == []
