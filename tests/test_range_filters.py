"""The range-rate filters on synthetic readings: the Kalman filter, the alpha-beta filter (its
gains against the Kalman filter's steady state) and the sliding line fit, with their gates."""

from __future__ import annotations

import numpy as np
import pytest

from twin.controller.alpha_beta import AlphaBetaFilter, kalata_gains
from twin.controller.kalman import MAX_REJECTS, ConstantVelocityKalman
from twin.controller.line_fit import SlidingLineFit

SIGMA, ACCEL, RATE = 0.02, 0.36, 50.0


def filters(gate: float = 4.0):
    return {
        "kalman": ConstantVelocityKalman(SIGMA, ACCEL, 0.6, gate),
        "alpha_beta": AlphaBetaFilter(SIGMA, ACCEL, 1 / RATE, gate),
        "line_fit": SlidingLineFit(0.34, SIGMA, ACCEL, gate),
    }


def track(f, t, z):
    rates = []
    for ti, zi in zip(t.tolist(), z.tolist(), strict=True):
        f.step(ti, zi)
        rates.append(f.rate_mps)
    return np.array(rates)


@pytest.mark.parametrize("name", ["kalman", "alpha_beta", "line_fit"])
def test_slowly_turning_range_rate_is_tracked_far_below_the_euler_noise(name):
    t = np.arange(0, 30, 1 / RATE)
    rdot = 0.5 * np.sin(0.3 * t)  # range acceleration up to 0.15 m/s^2
    r = 1.5 + np.cumsum(rdot) / RATE
    z = r + np.random.default_rng(1).normal(0, SIGMA, t.size)
    est = track(filters()[name], t, z)
    euler = np.diff(z) * RATE
    settled = t > 3
    err = np.sqrt(np.mean((est - rdot)[settled] ** 2))
    euler_err = np.sqrt(np.mean((euler - rdot[1:])[settled[1:]] ** 2))
    assert euler_err > 1.2
    assert err < 0.06, err


def test_alpha_beta_gains_are_the_kalman_filters_steady_state():
    T = 1 / RATE
    kf = ConstantVelocityKalman(SIGMA, ACCEL, 0.6, 0.0)
    for n in range(3000):
        kf.step(n * T, 0.0)
    F = np.array([[1, T], [0, 1]])
    G = np.array([[T**2 / 2], [T]])
    prior = F @ np.array([[kf.p11, kf.p12], [kf.p12, kf.p22]]) @ F.T + ACCEL**2 * G @ G.T
    gain = prior[:, 0] / (prior[0, 0] + SIGMA**2)
    alpha, beta = kalata_gains(ACCEL * T**2 / SIGMA)
    assert 0.05 < alpha < 0.2
    assert gain[0] == pytest.approx(alpha, rel=1e-9)
    assert gain[1] * T == pytest.approx(beta, rel=1e-9)


def test_alpha_beta_starts_with_a_two_point_difference():
    f = AlphaBetaFilter(SIGMA, ACCEL, 0.02, 4.0)
    f.step(0.0, 1.0)
    f.step(0.02, 0.99)
    assert f.rate_mps == pytest.approx(-0.5)
    assert f.range_m == pytest.approx(0.99)


def test_line_fit_is_exact_on_a_line_and_forgets_beyond_its_window():
    f = SlidingLineFit(0.5, SIGMA, ACCEL, 4.0)
    t = np.arange(0, 2, 0.02)
    track(f, t, 2.0 - 0.3 * t)
    assert f.rate_mps == pytest.approx(-0.3, abs=1e-9)
    assert f.range_m == pytest.approx(2.0 - 0.3 * t[-1], abs=1e-9)
    assert len(f.points) == 25


@pytest.mark.parametrize("name", ["kalman", "alpha_beta", "line_fit"])
def test_gate_drops_a_long_outlier_and_follows_a_real_jump(name):
    t = np.arange(0, 4, 1 / RATE)
    z = 1.5 - 0.2 * t + np.random.default_rng(2).normal(0, SIGMA, t.size)
    z[100] += 0.5  # a non-line-of-sight reading
    f = filters()[name]
    track(f, t[:100], z[:100])
    before = f.rate_mps
    assert not f.step(t[100], z[100])
    assert f.rejected == 1 and f.rate_mps == before
    ungated = filters(gate=0.0)[name]
    track(ungated, t[:101], z[:101])
    assert abs(ungated.rate_mps - before) > 0.1
    track(f, t[101:110], z[101:110])
    jumped = z[110:] + 1.0  # the range really moved: believed after MAX_REJECTS readings
    track(f, t[110:], jumped)
    assert f.rejected == 1 + MAX_REJECTS
    assert f.range_m == pytest.approx(1.5 - 0.2 * t[-1] + 1.0, abs=0.05)
    assert f.rate_mps == pytest.approx(-0.2, abs=0.1)


@pytest.mark.parametrize("name", ["kalman", "alpha_beta", "line_fit"])
def test_reset_restarts_at_zero_rate(name):
    f = filters()[name]
    track(f, np.arange(0, 1, 0.02), 1.5 - 0.2 * np.arange(0, 1, 0.02))
    f.reset()
    assert not f.started
    f.step(5.0, 1.0)
    assert f.rate_mps == 0.0 and f.range_m == 1.0
