"""Range-rate by Euler difference at the measured loop time, as in the paper's lab; the
estimators' declared interfaces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.controller import (
    Estimator,
    RangeFilter,
    RangeRateEstimator,
    RangeRatePipeline,
    euler_rate,
    make_estimator,
    make_filter,
)
from twin.paths import DEFAULT_SCENARIO
from twin.robot.mocap import MocapFrame
from twin.scenario import load_scenario


def test_first_rate_is_zero_then_differences():
    est = RangeRateEstimator((0.0, 0.0))
    assert est.update(1.0, 0.0, 0.0) == (1.0, 0.0, pytest.approx(float("nan"), nan_ok=True))
    r, rdot, period = est.update(1.1, 0.0, 0.02)
    assert r == pytest.approx(1.1) and period == pytest.approx(0.02)
    assert rdot == pytest.approx(5.0)


def test_measured_period_not_nominal():
    est = RangeRateEstimator((0.0, 0.0))
    est.update(1.0, 0.0, 0.0)
    _, rdot, period = est.update(1.0, 0.03, 0.025)
    assert period == pytest.approx(0.025)
    assert rdot == pytest.approx(((1.0 + 0.03**2) ** 0.5 - 1.0) / 0.025)


def test_reset_restarts_at_zero_rate():
    est = RangeRateEstimator((0.0, 0.0))
    est.update(1.0, 0.0, 0.0)
    est.reset()
    assert est.update(2.0, 0.0, 1.0)[1] == 0.0


def test_euler_rate_is_the_difference_with_its_first_and_zero_period_rules():
    assert euler_rate(1.1, 0.02, 1.0, 0.0, 9.0) == (pytest.approx(5.0), pytest.approx(0.02))
    rdot, period = euler_rate(1.0, 0.5, None, 0.0, 9.0)
    assert rdot == 0.0 and math.isnan(period)  # the first range
    assert euler_rate(1.2, 0.5, 1.0, 0.5, -0.25) == (-0.25, 0.0)  # T = 0 keeps the held rate


def test_the_pipeline_and_the_paper_estimator_give_the_same_euler_floats():
    """Both call ``euler_rate``: the MoCap pipeline (kind "euler_loop" through
    RangeRatePipeline) gives the paper estimator's floats bit for bit."""
    scenario = load_scenario(DEFAULT_SCENARIO)
    pipeline = RangeRatePipeline(scenario.estimator, scenario.ranging, (0.1, -0.2), 0.6)
    paper = RangeRateEstimator((0.1, -0.2))
    rng = np.random.default_rng(3)
    t_ns = 0
    for n in range(300):
        t_ns += int(rng.integers(15_000_000, 25_000_000))
        x, y = (float(v) for v in rng.uniform(-2.0, 2.0, 2))
        frame = MocapFrame(n, t_ns - 5_000_000, t_ns - 1_000_000, x, y, 0.0, True)
        assert pipeline.update_frame(frame, t_ns) == paper.update_frame(frame, t_ns)


def test_every_estimator_is_an_estimator_and_every_filter_a_range_filter():
    scenario = load_scenario(DEFAULT_SCENARIO)
    radio = load_scenario(DEFAULT_SCENARIO, ['ranging.source="radio"'])
    for estimator in (make_estimator(scenario), make_estimator(radio)):
        assert isinstance(estimator, Estimator)
    for kind in ("kalman", "alpha_beta", "line_fit"):
        config = load_scenario(DEFAULT_SCENARIO, [f'estimator.kind="{kind}"']).estimator
        assert isinstance(make_filter(config, 0.6), RangeFilter)
    assert not isinstance(object(), Estimator) and not isinstance(object(), RangeFilter)


def test_the_paper_estimator_has_range_at_once_and_refuses_a_radio_feed():
    estimator = RangeRateEstimator((0.0, 0.0))
    assert estimator.has_range(None, 0) and estimator.newest_arrival_ns == 0
    with pytest.raises(TypeError, match="RangeRatePipeline"):
        estimator.attach(None)
