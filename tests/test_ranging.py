"""The ranging radio: its readings' statistics, determinism, stream independence and the feed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.robot.ranging import RadioRanging, RangeFeed, RangingConfig

SEED = np.random.SeedSequence(12345)
LONG_NS = 2_000 * 10**9  # 40,000 readings at 20 Hz


def radio(**kw) -> RadioRanging:
    config = RangingConfig(source="radio", **{"rate_hz": 20.0, "latency_s": 0.01, **kw})
    return RadioRanging(config, LONG_NS, SEED)


def values(sensor: RadioRanging, true_m: float = 2.0) -> np.ndarray:
    out = [sensor.measure(n, true_m) for n in range(sensor.count)]
    return np.array([math.nan if r is None else r.range_m for r in out])


def test_noise_bias_and_scale():
    z = values(radio(noise_std_m=0.05, bias_m=0.1, scale_error=0.02))
    assert np.isfinite(z).all()
    assert z.mean() == pytest.approx(2.0 * 1.02 + 0.1, abs=0.002)
    assert z.std() == pytest.approx(0.05, rel=0.02)


def test_outliers_are_a_positive_exponential_excess_at_the_configured_rate():
    sensor = radio(noise_std_m=0.0, outlier_probability=0.1, outlier_mean_m=0.4)
    excess = values(sensor) - 2.0
    flagged = sensor.outlier_mask[: excess.size]
    assert flagged.mean() == pytest.approx(0.1, rel=0.05)
    assert (excess[~flagged] == 0).all() and (excess[flagged] > 0).all()
    assert excess[flagged].mean() == pytest.approx(0.4, rel=0.05)
    assert excess[flagged].std() == pytest.approx(0.4, rel=0.08)  # exponential: std = mean


def test_losses_give_no_reading_and_readings_are_never_negative():
    sensor = radio(noise_std_m=0.5, loss_probability=0.25)
    z = values(sensor, true_m=0.2)
    lost = np.isnan(z)
    assert lost.mean() == pytest.approx(0.25, rel=0.05)
    np.testing.assert_array_equal(lost, sensor.lost_mask[: z.size])
    assert (z[~lost] >= 0).all() and (z[~lost] == 0).any()


def test_same_seed_same_readings_and_turning_outliers_on_keeps_the_noise():
    plain = values(radio(noise_std_m=0.05))
    np.testing.assert_array_equal(plain, values(radio(noise_std_m=0.05)))
    outliers = radio(noise_std_m=0.05, outlier_probability=0.2)
    with_outliers = values(outliers)
    clean = ~outliers.outlier_mask[: plain.size]
    np.testing.assert_array_equal(plain[clean], with_outliers[clean])
    other = RadioRanging(RangingConfig("radio", 20.0, noise_std_m=0.05), LONG_NS,
                         np.random.SeedSequence(1))
    assert not np.array_equal(plain, values(other))


def test_reading_times():
    sensor = radio()
    reading = sensor.measure(7, 1.0)
    assert (reading.capture_ns, reading.arrival_ns) == (350_000_000, 360_000_000)
    times = sensor.capture_times_ns(120_000_000)
    np.testing.assert_array_equal(times, [0, 50_000_000, 100_000_000])


def test_feed_delivers_readings_once_they_have_arrived():
    feed = RangeFeed(radio(noise_std_m=0.0))
    feed.capture(0, 1.0)
    feed.capture(1, 1.1)
    assert feed.take(9_999_999) == []
    assert [r.range_m for r in feed.take(10_000_000)] == [1.0]
    assert [r.range_m for r in feed.take(10**9)] == [1.1]
    assert feed.take(10**9) == []


def test_emulated_feed_takes_due_readings_from_the_measured_range():
    feed = RangeFeed(radio(noise_std_m=0.0), emulate=True)
    assert feed.take(0, math.nan) == []  # nothing measured yet
    assert feed.take(5_000_000, 1.5) == []  # reading 0 taken from 1.5 m, arrives at 10 ms
    got = feed.take(55_000_000, 1.6)  # reading 1 (at 50 ms) taken now from 1.6 m
    assert [(r.number, r.range_m) for r in got] == [(0, 1.5)]
    assert [(r.number, r.range_m) for r in feed.take(60_000_000, 1.7)] == [(1, 1.6)]
