"""Range-rate by Euler difference at the measured loop time, as in the paper's lab."""

from __future__ import annotations

import pytest

from twin.controller.estimator import RangeRateEstimator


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
