"""What a law receives, tick by tick, for every estimator kind and range source (docs/laws.md).

A recording law returns every field of ``m`` it is given as a diagnostic, so the trace holds,
on the same row, what the law received (``law_*``) and what the controller logged
(``range_meas_m``, ``range_rate_est_mps``). The documented rules are checked on every row
where the law ran (``law_t == t_s``).
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from twin.controller.range_pipeline import make_filter
from twin.law.record import Measurement
from twin.scenario import load_scenario
from twin.sim.loop import run_scenario
from twin.units import NS_PER_S

from .law_fixtures import write_scenario

RECORDING_LAW = '''
"""Returns what it was given: every field of m as a diagnostic."""


def probe(m):
    e = m.range_m - m.circles.desired_m
    w = -m.speed_mps / m.circles.desired_m - 0.8 * e - 1.0 * max(-0.6, min(0.6, m.range_rate_mps))
    return w, {"t": m.t_s, "r": m.range_m, "rdot": m.range_rate_mps,
               "capture": m.reading_time_s, "arrival": m.reading_arrival_s}


probe.diagnostics = ("t", "r", "rdot", "capture", "arrival")
'''
KINDS = ("euler_loop", "euler_stamp", "kalman", "alpha_beta", "line_fit")
FILTERS = ("kalman", "alpha_beta", "line_fit")
RADIO = ["ranging.source=radio", "ranging.noise_std_m=0.03", "ranging.rate_hz=30",
         "ranging.latency_s=0.005"]


@pytest.fixture
def recording(tmp_path, monkeypatch):
    folder = tmp_path / "laws"
    folder.mkdir()
    (folder / "recording.py").write_text(RECORDING_LAW, encoding="utf-8")
    monkeypatch.syspath_prepend(str(folder))
    importlib.invalidate_caches()
    return write_scenario(tmp_path, law="recording:probe", params="", duration_s=6.0)


def _run(path, kind: str, source: str):
    overrides = [f"estimator.kind={kind}", *(RADIO if source == "radio" else [])]
    scenario = load_scenario(path, overrides)
    result = run_scenario(scenario, engine="python")
    assert result.summary["status"] == "ok", result.summary.get("error")
    cols = result.trace.columns
    ran = cols["law_t"] == cols["t_s"]  # rows where the law was called (NaN != t elsewhere)
    assert ran.sum() > 200
    return scenario, cols, ran


@pytest.mark.parametrize("source", ["mocap", "radio"])
@pytest.mark.parametrize("kind", KINDS)
def test_what_the_law_receives_is_the_documented_value(recording, kind, source):
    _, cols, ran = _run(recording, kind, source)
    r, rdot = cols["law_r"][ran], cols["law_rdot"][ran]
    meas, est = cols["range_meas_m"][ran], cols["range_rate_est_mps"][ran]
    # every kind: m.range_rate_mps is the trace's range_rate_est_mps
    np.testing.assert_array_equal(rdot, est)
    if kind in FILTERS:
        # a filter's estimate predicted to the tick, not the newest reading
        assert np.mean(r == meas) < 0.05
    else:
        # the Euler kinds: m.range_m is the newest reading, the trace's range_meas_m
        np.testing.assert_array_equal(r, meas)


@pytest.mark.parametrize("source", ["mocap", "radio"])
def test_the_reading_stamps_are_the_newest_readings(recording, source):
    scenario, cols, ran = _run(recording, "kalman", source)
    t, capture, arrival = cols["t_s"][ran], cols["law_capture"][ran], cols["law_arrival"][ran]
    latency = scenario.ranging.latency_s if source == "radio" else scenario.mocap.latency_s
    np.testing.assert_allclose(arrival - capture, latency, atol=1e-9)
    assert np.all(t - arrival >= 0.0)  # arrived by the tick
    assert np.all(np.diff(capture) >= 0.0)
    period = 1.0 / (scenario.ranging.rate_hz if source == "radio" else scenario.mocap.rate_hz)
    np.testing.assert_allclose(capture / period, np.round(capture / period), atol=1e-6)
    if source == "mocap":  # one new frame per call: always the newest one by the tick
        assert np.all(t - arrival < period + 1e-9)
        assert np.all(np.diff(capture) > 0.0)
    else:  # readings arrive at 30 Hz, the law runs at 50 Hz: stamps repeat while held
        assert np.mean(np.diff(capture) == 0.0) > 0.2


def test_a_filters_range_is_its_estimate_predicted_over_the_readings_wait(recording):
    """MoCap + Kalman: re-running the filter on the trace's readings at their stamps, restarted
    after each watchdog stop, gives m.range_m = r_hat + rdot_hat (t_s - arrival) and
    m.range_rate_mps = rdot_hat exactly."""
    scenario, cols, ran = _run(recording, "kalman", "mocap")
    assert cols["stale"].sum() > 0  # the run has a watchdog stop, so the restart is exercised
    f = make_filter(scenario.estimator, scenario.robot.speed_mps)
    expected_r, expected_rdot = [], []
    for k in np.flatnonzero(ran):
        if k and cols["stale"][k - 1]:
            f.reset()  # the first valid frame after a watchdog stop restarts the estimate
        f.step(round(cols["law_capture"][k] * NS_PER_S) / NS_PER_S, float(cols["range_meas_m"][k]))
        horizon = (round(cols["t_s"][k] * NS_PER_S) - round(cols["law_arrival"][k] * NS_PER_S))
        expected_r.append(f.range_m + f.rate_mps * horizon / NS_PER_S)
        expected_rdot.append(f.rate_mps)
    np.testing.assert_allclose(cols["law_r"][ran], expected_r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cols["law_rdot"][ran], expected_rdot, rtol=0, atol=1e-12)


def test_a_radio_filter_holds_its_estimate_between_readings(recording):
    """Radio + alpha-beta: between two readings the law's range moves only by rdot x the wait."""
    _, cols, ran = _run(recording, "alpha_beta", "radio")
    r, rdot = cols["law_r"][ran], cols["law_rdot"][ran]
    base = r - rdot * (cols["t_s"][ran] - cols["law_arrival"][ran])
    same = np.diff(cols["law_capture"][ran]) == 0.0
    assert same.sum() > 50
    np.testing.assert_allclose(np.diff(base)[same], 0.0, atol=1e-12)
    np.testing.assert_array_equal(np.diff(rdot)[same], 0.0)


def test_positional_measurements_keep_working():
    """The stamps and the neighbours are the last three fields, with defaults: nine positional
    fields still build a Measurement."""
    from twin.control.circles import Circles

    m = Measurement(1.0, 0.02, 1.2, -0.1, math.nan, 0.6, Circles(1.0, 0.7, 0.4), "cw", {})
    assert math.isnan(m.reading_time_s) and math.isnan(m.reading_arrival_s)
    assert m.neighbours == ()
    assert Measurement._fields[-3:] == ("reading_time_s", "reading_arrival_s", "neighbours")
