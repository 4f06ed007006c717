"""Range from a ranging radio in closed-loop runs: the trace's statistics, the filters' gain over
the Euler difference, the true range-rate column, and MoCap runs unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.robot.ranging import RangingConfig
from twin.scenario import load_scenario
from twin.sim.compiled import glue
from twin.sim.loop import run_scenario
from twin.trace.columns import COLUMN_NAMES

from .conftest import ENGINES, PAPER_MULTI

RADIO_5CM_20HZ = {
    "duration_s": 100.0,
    "ranging.source": "radio",
    "ranging.rate_hz": 20.0,
    "ranging.noise_std_m": 0.05,
    "ranging.latency_s": 0.005,
    "estimator.kind": "kalman",
}


def _reading_errors(result, config: RangingConfig) -> np.ndarray:
    """Each radio reading the controller used, minus the true range at its capture instant.

    Every tick here has a new MoCap frame, so the reading in the trace is the newest one that
    had arrived: number n = floor((t - latency) / period); the true range at t_n is interpolated
    from the ticks' true ranges (curvature error ~1e-5 m).
    """
    cols = result.trace.view()
    t, meas, r = cols["t_s"], cols["range_meas_m"], cols["range_m"]
    period, latency = 1.0 / config.rate_hz, config.latency_s
    number = np.floor((t - latency) / period + 1e-9)
    keep = np.isfinite(meas) & (number >= 0)
    number, meas = number[keep], meas[keep]
    first = np.flatnonzero(np.diff(number, prepend=-1) > 0)  # one row per reading
    captured = number[first] * period
    return meas[first] - np.interp(captured, t, r)


def test_radio_noise_in_the_trace_has_the_configured_std():
    scenario = load_scenario(PAPER_MULTI, RADIO_5CM_20HZ)
    errors = _reading_errors(run_scenario(scenario), scenario.ranging)
    assert errors.size > 1900  # 100 s at 20 Hz
    assert abs(errors.mean()) < 0.005
    assert errors.std() == pytest.approx(0.05, rel=0.05)


def test_radio_outliers_in_the_trace_have_the_configured_rate():
    p, mean, sigma, threshold = 0.1, 0.5, 0.05, 0.2
    overrides = {**RADIO_5CM_20HZ, "ranging.outlier_probability": p, "ranging.outlier_mean_m": mean}
    scenario = load_scenario(PAPER_MULTI, overrides)
    errors = _reading_errors(run_scenario(scenario), scenario.ranging)
    # An outlier adds Exp(mean) to N(0, sigma^2); it reads above the threshold c with probability
    # P(N + E > c) = Phi(-c / sigma)
    #                + exp(-c / mean + sigma^2 / (2 mean^2)) Phi(c / sigma - sigma / mean).
    phi = lambda x: 0.5 * math.erfc(-x / math.sqrt(2))  # noqa: E731
    seen = phi(-threshold / sigma) + math.exp(
        -threshold / mean + sigma**2 / (2 * mean**2)
    ) * phi(threshold / sigma - sigma / mean)
    false_alarm = phi(-threshold / sigma)
    above = np.mean(errors > threshold)
    rate = (above - false_alarm) / (seen - false_alarm)
    assert rate == pytest.approx(p, rel=0.2)
    assert np.median(errors) == pytest.approx(0.0, abs=0.01)


@pytest.mark.parametrize("kind", ["kalman", "alpha_beta", "line_fit"])
def test_a_filter_cuts_the_range_rate_error_threefold_at_2cm_50hz(kind):
    radio = {"duration_s": 60.0, "ranging.source": "radio", "ranging.rate_hz": 50.0,
             "ranging.noise_std_m": 0.02}  # fmt: skip
    euler = run_scenario(load_scenario(PAPER_MULTI, {**radio, "estimator.kind": "euler_loop"}))
    filtered = run_scenario(load_scenario(PAPER_MULTI, {**radio, "estimator.kind": kind}))
    e, f = euler.summary["range_rate_error_rms_mps"], filtered.summary["range_rate_error_rms_mps"]
    assert e > 1.0  # about sqrt(2) 2 cm / 20 ms
    assert f * 3 <= e, (kind, f, e)
    assert filtered.summary["timing"]["engine"] == "python"


@pytest.mark.parametrize("engine", ENGINES)
def test_true_range_rate_matches_the_finite_difference_of_the_true_range(engine):
    result = run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 30.0}), engine=engine)
    cols = result.trace.view()
    t, r, rdot = cols["t_s"], cols["range_m"], cols["range_rate_true_mps"]
    central = (r[2:] - r[:-2]) / (t[2:] - t[:-2])
    difference = central - rdot[1:-1]
    assert np.abs(rdot).max() > 0.4  # the run does approach and leave the target
    assert np.sqrt(np.mean(difference**2)) < 0.01
    # sign: the range shrinks while the estimate says it does
    assert np.corrcoef(central, rdot[1:-1])[0, 1] > 0.99
    summary = result.summary
    assert summary["range_error_rms_m"] < 0.005  # MoCap: 0.3 mm noise; a frame is ~16 ms old
    assert summary["range_rate_error_rms_mps"] < 0.2


def test_compiled_loop_covers_only_mocap_euler():
    paper = load_scenario(PAPER_MULTI)
    assert glue.supports(paper)
    assert glue.supports(load_scenario(PAPER_MULTI, {"estimator.kind": "euler_stamp"}))
    for overrides in ({"ranging.source": "radio"}, {"estimator.kind": "kalman"},
                      {"estimator.kind": "line_fit"}, {"estimator.kind": "alpha_beta"},
                      {"ranging.source": "radio", "estimator.kind": "euler_loop"}):  # fmt: skip
        assert not glue.supports(load_scenario(PAPER_MULTI, overrides)), overrides


@pytest.mark.parametrize("engine", ENGINES)
def test_explicit_mocap_and_old_clock_key_give_the_same_numbers(engine):
    short = {"duration_s": 10.0, "mocap.rate_hz": 125.0}  # 125 Hz frames: the clocks differ
    pairs = [
        ({}, {"ranging.source": "mocap", "estimator.kind": "euler_loop"}),
        ({"controller.range_rate_clock": "loop"}, {}),
        ({"controller.range_rate_clock": "frame"}, {"estimator.kind": "euler_stamp"}),
    ]
    for old, new in pairs:
        a = run_scenario(load_scenario(PAPER_MULTI, {**short, **old}), engine=engine)
        b = run_scenario(load_scenario(PAPER_MULTI, {**short, **new}), engine=engine)
        for name in COLUMN_NAMES:
            np.testing.assert_array_equal(a.trace.view()[name], b.trace.view()[name], name)
    loop = run_scenario(load_scenario(PAPER_MULTI, short), engine=engine)
    assert not np.array_equal(
        loop.trace.view()["range_rate_est_mps"], b.trace.view()["range_rate_est_mps"]
    )


def test_radio_runs_are_deterministic_and_the_seed_matters():
    radio = {**RADIO_5CM_20HZ, "duration_s": 8.0, "ranging.outlier_probability": 0.1,
             "ranging.loss_probability": 0.1, "estimator.kind": "line_fit"}  # fmt: skip
    a = run_scenario(load_scenario(PAPER_MULTI, radio))
    b = run_scenario(load_scenario(PAPER_MULTI, radio))
    for name in COLUMN_NAMES:
        np.testing.assert_array_equal(a.trace.view()[name], b.trace.view()[name], name)
    c = run_scenario(load_scenario(PAPER_MULTI, {**radio, "seed": 1}))
    assert not np.array_equal(a.trace.view()["range_meas_m"], c.trace.view()["range_meas_m"])
    # the MoCap streams are those of a MoCap run: the radio's stream came last
    m = run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 8.0}), engine="python")
    assert a.summary["mocap_frames_lost"] == m.summary["mocap_frames_lost"]


def test_before_the_radios_first_reading_the_robot_goes_straight_then_steers():
    radio = {"duration_s": 2.0, "ranging.source": "radio", "ranging.latency_s": 0.07,
             "ranging.loss_probability": 0.2, "estimator.kind": "alpha_beta"}  # fmt: skip
    result = run_scenario(load_scenario(PAPER_MULTI, radio))
    cols = result.trace.view()
    early = cols["t_s"] < 0.07
    assert np.isnan(cols["range_meas_m"][early]).all()
    assert (cols["turn_rate_cmd_radps"][early] == 0).all() and not cols["stale"][early].any()
    later = cols["t_s"] > 0.2
    assert np.isfinite(cols["range_meas_m"][later]).all()
    assert np.abs(cols["turn_rate_cmd_radps"][later]).max() > 0.05
    assert result.summary["status"] == "ok" and result.summary["watchdog_stops"] == 0
