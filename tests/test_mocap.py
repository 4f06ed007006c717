"""Simulated MoCap: noise level, latency, Gilbert occlusion statistics, blackouts, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twin.robot.mocap import MocapSensor, gilbert_losses
from twin.scenario import MocapConfig


def config(**kw) -> MocapConfig:
    base = dict(
        rate_hz=100.0,
        position_noise_m=0.001,
        yaw_noise_rad=math.radians(0.5),
        latency_s=0.006,
        dropout_rate=0.0,
        dropout_burst_s=0.05,
        blackouts_s=(),
    )
    base.update(kw)
    return MocapConfig(**base)


def sensor(seed: int = 0, **kw) -> MocapSensor:
    noise, drop = np.random.SeedSequence(seed).spawn(2)
    return MocapSensor(
        config(**kw), 200 * 10**9, np.random.default_rng(noise), np.random.default_rng(drop)
    )


def test_noise_has_the_configured_spread():
    s = sensor()
    xs = np.array([s.measure(n, 1.0, 2.0, 0.3).x_m for n in range(5000)])
    yaws = np.array([s.measure(n, 1.0, 2.0, 0.3).yaw_rad for n in range(5000)])
    assert np.std(xs) == pytest.approx(0.001, rel=0.05)
    assert np.mean(xs) == pytest.approx(1.0, abs=1e-4)
    assert np.std(yaws) == pytest.approx(math.radians(0.5), rel=0.05)


def test_latency_and_newest_frame():
    s = sensor()
    f = s.measure(3, 0.0, 0.0, 0.0)
    assert f.capture_ns == 30_000_000 and f.arrival_ns == 36_000_000
    assert s.newest_frame_number(5_999_999) == -1
    assert s.newest_frame_number(36_000_000) == 3
    assert s.newest_frame_number(45_999_999) == 3


def test_gilbert_chain_matches_rate_and_burst_length():
    lost = gilbert_losses(200_000, 0.1, 5.0, np.random.default_rng(1))
    assert lost.mean() == pytest.approx(0.1, abs=0.01)
    edges = np.flatnonzero(np.diff(lost.astype(int)) == 1).size
    assert lost.sum() / edges == pytest.approx(5.0, rel=0.1)


def test_lost_frames_are_nan_and_blackouts_are_total():
    s = sensor(blackouts_s=((1.0, 1.5),))
    frames = [s.measure(n, 1.0, 1.0, 0.0) for n in range(90, 160)]
    lost = [f.frame_number for f in frames if not f.valid]
    assert lost == list(range(100, 150))
    assert all(math.isnan(f.x_m) for f in frames if not f.valid)


def test_same_seed_same_frames():
    first, second = sensor(7, dropout_rate=0.2), sensor(7, dropout_rate=0.2)
    a = [first.measure(n, 1.0, 1.0, 0.0) for n in range(200)]
    b = [second.measure(n, 1.0, 1.0, 0.0) for n in range(200)]
    assert any(not f.valid for f in a)
    np.testing.assert_equal(np.array(a, dtype=float), np.array(b, dtype=float))


def _chain_frame_by_frame(n, rate, burst_frames, rng):
    """The Gilbert chain as its definition reads, one frame at a time."""
    lost = np.zeros(n, dtype=bool)
    if rate <= 0 or n == 0:
        return lost
    leave = 1.0 / max(burst_frames, 1.0)
    enter = min(1.0, rate * leave / (1.0 - rate))
    draws = rng.random(n)
    state = bool(draws[0] < rate)
    for i in range(n):
        if i:
            state = draws[i] >= leave if state else draws[i] < enter
        lost[i] = state
    return lost


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(0, 2000),
    rate=st.floats(0.0, 0.95),
    burst=st.floats(0.2, 50.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_vectorised_gilbert_chain_is_the_frame_by_frame_chain(n, rate, burst, seed):
    vectorised = gilbert_losses(n, rate, burst, np.random.default_rng(seed))
    np.testing.assert_array_equal(
        vectorised, _chain_frame_by_frame(n, rate, burst, np.random.default_rng(seed))
    )
