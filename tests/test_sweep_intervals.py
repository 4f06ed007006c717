"""The 95 % Wilson interval every sweep rate carries (``sweep.intervals``)."""

from __future__ import annotations

import math

import pytest

from twin.sweeps.intervals import Z_95, wilson


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    (0, 10, 0.0, 0.27753),       # textbook values (Wilson 1927; Agresti & Coull 1998)
    (5, 10, 0.23659, 0.76341),
    (10, 10, 0.72247, 1.0),
    (1, 30, 0.00591, 0.16670),
    (12, 24, 0.31427, 0.68573),
])
def test_known_intervals(k, n, low, high):
    rate = wilson(k, n)
    assert rate.low == pytest.approx(low, abs=5e-5)
    assert rate.high == pytest.approx(high, abs=5e-5)
    assert rate.rate == k / n


def test_interval_holds_the_rate_is_inside_0_1_and_mirrors():
    for n in (1, 2, 7, 30, 200):
        for k in range(n + 1):
            r = wilson(k, n)
            assert 0.0 <= r.low <= r.rate <= r.high <= 1.0
            mirror = wilson(n - k, n)
            assert r.low == pytest.approx(1.0 - mirror.high, abs=1e-12)


def test_more_runs_narrow_the_interval():
    assert wilson(30, 100).high - wilson(30, 100).low < wilson(3, 10).high - wilson(3, 10).low


def test_no_run_has_no_rate_and_the_whole_interval():
    r = wilson(0, 0)
    assert math.isnan(r.rate) and (r.low, r.high) == (0.0, 1.0)
    assert r.text() == "0/0 (no run)" and r.as_dict()["rate"] is None


def test_text_and_json_carry_count_runs_and_interval():
    r = wilson(3, 12)
    assert r.text() == "3/12 = 25 % (95 % CI 8.9-53 %)"
    assert r.short() == "25 %, 95 % CI 8.9-53 %" and wilson(0, 0).short() == "no run"
    d = r.as_dict()
    assert d["count"] == 3 and d["runs"] == 12 and d["ci95"] == [r.low, r.high]


@pytest.mark.parametrize(("k", "n"), [(-1, 3), (4, 3), (1.5, 3), (True, 3)])
def test_bad_counts_are_refused(k, n):
    with pytest.raises(ValueError, match="wilson"):
        wilson(k, n)


def test_z_is_the_95_percent_quantile():
    assert math.erf(Z_95 / math.sqrt(2.0)) == pytest.approx(0.95, abs=1e-12)
