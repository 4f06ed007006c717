"""The compiled loop gives the Python loop's numbers: every column, every event, the summary."""

from __future__ import annotations

import numpy as np
import pytest

from twin.errors import ScenarioError
from twin.paths import SCENARIOS_DIR
from twin.scenario import load_scenario
from twin.sim.engine import engine_choice
from twin.sim.loop import run_scenario

from .conftest import PAPER_MULTI, requires_compiled_loop

pytestmark = requires_compiled_loop

LAB_NOISY = SCENARIOS_DIR / "lab_noisy.toml"

CASES = {
    "paper multi-entry": (PAPER_MULTI, {"duration_s": 30.0}),
    "lab noise, occlusion bursts, watchdog": (LAB_NOISY, {"duration_s": 40.0}),
    "frame clock, 125 Hz MoCap, ccw": (
        PAPER_MULTI,
        {"duration_s": 20.0, "controller.range_rate_clock": "frame", "mocap.rate_hz": 125.0,
         "controller.direction": "ccw", "controller.jitter_s": 0.003},
    ),
    "blackout, zero latencies": (
        LAB_NOISY,
        {"duration_s": 20.0, "mocap.blackouts_s": [[5.0, 5.6]], "mocap.latency_s": 0.0,
         "link.latency_s": 0.0},
    ),
    "saturating turn rates": (
        PAPER_MULTI,
        {"duration_s": 20.0, "robot.speed_mps": 0.8, "controller.kappa": 0.2},
    ),
}  # fmt: skip


def _columns_differ(a, b) -> list[str]:
    va, vb = a.trace.view(), b.trace.view()
    return [name for name in va if not np.array_equal(va[name], vb[name], equal_nan=True)]


def _without_timing(summary: dict) -> dict:
    return {key: value for key, value in summary.items() if key != "timing"}


@pytest.mark.parametrize("case", CASES)
def test_compiled_and_python_loops_give_the_same_run(case):
    path, overrides = CASES[case]
    scenario = load_scenario(path, overrides)
    python = run_scenario(scenario, engine="python")
    compiled = run_scenario(scenario, engine="compiled")
    assert compiled.summary["timing"]["engine"] == "compiled"
    assert python.summary["timing"]["engine"] == "python"
    assert compiled.trace.n == python.trace.n > 0
    assert _columns_differ(python, compiled) == []
    assert compiled.trace.events == python.trace.events
    assert _without_timing(compiled.summary) == _without_timing(python.summary)
    assert compiled.summary["timing"]["physics_steps"] == python.summary["timing"]["physics_steps"]


def test_the_cases_exercise_what_they_claim():
    """Guards the equivalence test against cases that quietly stop covering a branch."""
    kinds = {}
    for case, (path, overrides) in CASES.items():
        result = run_scenario(load_scenario(path, overrides), engine="compiled")
        kinds[case] = {event.kind for event in result.trace.events}
    assert "watchdog_stop" in kinds["lab noise, occlusion bursts, watchdog"]
    assert "watchdog_stop" in kinds["blackout, zero latencies"]
    assert "saturation" in kinds["saturating turn rates"]
    assert "stale_mocap" in kinds["lab noise, occlusion bursts, watchdog"]


def test_auto_takes_the_compiled_loop_where_it_applies():
    assert engine_choice(load_scenario(PAPER_MULTI), "auto").engine == "compiled"
    cao = load_scenario(PAPER_MULTI, {"controller.law": "cao"})
    assert engine_choice(cao, "auto").engine == "python"
    bearing = load_scenario(PAPER_MULTI, {"controller.bearing_source": "true"})
    assert engine_choice(bearing, "auto").engine == "python"


def test_asking_for_the_compiled_loop_where_it_does_not_apply_names_the_rule():
    cao = load_scenario(PAPER_MULTI, {"controller.law": "cao"})
    with pytest.raises(ScenarioError, match="engine = 'compiled'.*law"):
        run_scenario(cao, engine="compiled")
    with pytest.raises(ScenarioError, match="engine = 'turbo': must be one of auto"):
        run_scenario(load_scenario(PAPER_MULTI), engine="turbo")


def _random_overrides(rng: np.random.Generator) -> dict:
    """A scenario drawn from the space the compiled loop covers (every branch it has)."""
    return {
        "duration_s": 6.0,
        "seed": int(rng.integers(1 << 30)),
        "robot.range_m": float(rng.uniform(0.5, 2.0)),
        "robot.bearing_deg": float(rng.uniform(0.0, 180.0)),
        "robot.speed_mps": float(rng.uniform(0.2, 0.8)),
        "robot.start_from_rest": bool(rng.integers(2)),
        "controller.kappa": float(rng.uniform(0.005, 0.3)),
        "controller.delta": float(rng.uniform(0.3, 0.9)),
        "controller.direction": str(rng.choice(["cw", "ccw"])),
        "controller.rate_hz": float(rng.choice([25.0, 50.0])),
        "controller.jitter_s": float(rng.uniform(0.0, 0.005)),
        "controller.stale_after_s": float(rng.uniform(0.05, 0.3)),
        "controller.range_rate_clock": str(rng.choice(["loop", "frame"])),
        "mocap.rate_hz": float(rng.choice([50.0, 100.0, 125.0, 250.0])),
        "mocap.position_noise_m": float(rng.uniform(0.0, 0.003)),
        "mocap.yaw_noise_deg": float(rng.uniform(0.0, 1.0)),
        "mocap.latency_s": float(rng.uniform(0.0, 0.03)),
        "mocap.dropout_rate": float(rng.uniform(0.0, 0.2)),
        "mocap.dropout_burst_s": float(rng.uniform(0.01, 0.3)),
        "link.latency_s": float(rng.uniform(0.0, 0.05)),
    }


@pytest.mark.parametrize("draw", range(12))
def test_random_scenarios_give_the_same_run_on_both_loops(draw):
    scenario = load_scenario(PAPER_MULTI, _random_overrides(np.random.default_rng(draw)))
    python = run_scenario(scenario, engine="python")
    compiled = run_scenario(scenario, engine="compiled")
    assert python.summary["status"] == compiled.summary["status"] == "ok"
    assert _columns_differ(python, compiled) == []
    assert compiled.trace.events == python.trace.events
    assert _without_timing(compiled.summary) == _without_timing(python.summary)


def test_objects_the_c_code_does_not_mirror_run_the_python_loop_and_say_why(monkeypatch):
    """``glue.covered`` checks the built controller and plant; where it finds them unlike
    what the C code mirrors, "auto" runs the Python loop (the summary says why) and
    "compiled" ends the run as an error naming the rule."""
    from twin.sim.compiled import glue

    scenario = load_scenario(PAPER_MULTI, {"duration_s": 2.0})
    monkeypatch.setattr(glue, "covered", lambda controller, plant: "a test's estimator")
    auto = run_scenario(scenario).summary
    assert auto["timing"]["engine"] == "python" and auto["status"] == "ok"
    assert "not what the compiled loop mirrors: a test's estimator" in auto["timing"][
        "engine_reason"]
    refused = run_scenario(scenario, engine="compiled").summary
    assert refused["status"] == "error" and "a test's estimator" in refused["error"]


def test_covered_checks_the_live_objects():
    from twin.controller.controller import CircumnavigationController
    from twin.scenario.streams import RunGenerators
    from twin.sim.compiled.glue import covered
    from twin.sim.plant import Plant

    def check(overrides):
        scenario = load_scenario(PAPER_MULTI, {"duration_s": 1.0, **overrides})
        plant = Plant(scenario, RunGenerators.from_seed(scenario.seed))
        return covered(CircumnavigationController(scenario), plant)

    assert check({}) is None
    assert "CaoLaw" in check({"controller.law": "cao"})
    assert "BLFLaw" in check({"controller.bearing_source": "true"})
    assert "RangeRatePipeline" in check({"estimator.kind": "kalman"})
