"""The dry-run's judgement (``lab.dryrun.compare``) on made-up figures: the checks, and the
note that points at loop timing when the closest approach disagrees."""

from __future__ import annotations

from twin.paths import DEFAULT_SCENARIO
from twin.scenario import load_scenario
from twin.standin.dryrun import compare, format_report

SCENARIO = load_scenario(DEFAULT_SCENARIO)


def judged(lab_min_m: float, lab_std_s: float) -> dict:
    lab = {"status": "ok", "safe": True, "loop_period_std_s": lab_std_s}
    offline = {"min_range_m": 0.6108, "aux_entries": 1, "loop_period_std_s": 0.0016}
    truth = {"range_m": [1.2, 0.69, lab_min_m, 0.9]}
    return compare(SCENARIO, lab, offline, truth, 0.02)


def test_agreement_passes_without_notes():
    report = judged(0.615, 0.0023)
    assert report["pass"] and report["notes"] == []


def test_a_disagreement_on_a_jittery_lab_loop_fails_and_says_why():
    report = judged(0.6497, 0.00228)  # measured at load 4 on this 2-core machine
    assert not report["pass"] and not report["checks"][-1]["pass"]
    assert "2.28 ms against 1.60 ms" in report["notes"][0]
    assert "note: the lab loop's period std" in format_report(report)


def test_a_disagreement_on_a_steady_lab_loop_has_no_timing_excuse():
    report = judged(0.6497, 0.0017)
    assert not report["pass"] and report["notes"] == []
