"""The ``E`` reading as the dsPic computes it (``twin.robot.dspic``): the encoder pulse count of
the last complete 10 ms period, an integer."""

from __future__ import annotations

import numpy as np
import pytest

from twin.robot.dspic import AGE_SD_S, MEAN_AGE_S, PERIOD_S, PULSE_M, DsPicSpeedCounter
from twin.robot.hardware import SPEED_UNIT_MPS


class Fed:
    """A counter fed ``speed(t)`` every 2 ms up to each instant it is read at (as the plant
    advances before ``E`` is answered)."""

    def __init__(self, speed, phase_s=0.0, dt=0.002):
        self.counter, self.speed, self.dt, self.t = DsPicSpeedCounter(phase_s), speed, dt, 0.0

    def read(self, t):
        while self.t <= t + 1e-12:
            self.counter.observe(self.t, self.speed(self.t), -self.speed(self.t))
            self.t += self.dt
        return self.counter.read(t)


def fed(speed, phase_s=0.0):
    return Fed(speed, phase_s)


def test_one_unit_is_one_pulse_per_period():
    assert pytest.approx(SPEED_UNIT_MPS) == PULSE_M / PERIOD_S
    assert MEAN_AGE_S == PERIOD_S and pytest.approx(0.01 / 12 ** 0.5) == AGE_SD_S


def test_a_constant_speed_reads_as_integers_within_one_unit():
    counter = fed(lambda t: 300.4 * SPEED_UNIT_MPS)
    readings = [counter.read(t) for t in np.arange(0.1, 0.9, 0.0037)]
    assert all(isinstance(v, int) for pair in readings for v in pair)
    left = np.array([r[0] for r in readings])
    assert set(left) <= {300, 301} and 300 in left and 301 in left  # the +-1 jitter
    assert abs(left.mean() - 300.4) < 0.1
    assert all(r[1] in (-300, -301) for r in readings)


def test_a_reading_is_the_mean_over_the_last_complete_period():
    """A speed ramp: the reading at t is the mean over [latch - 10 ms, latch], latch the last
    10 ms boundary (shifted by the phase) at or before t: on average 10 ms old."""
    ramp = lambda t: 1.0 * t  # noqa: E731 [m/s]: 1 m/s^2
    for phase in (0.0, 0.0042):
        counter = fed(ramp, phase)
        for t in (0.2031, 0.5555, 0.7):
            latch = phase + np.floor((t - phase) / PERIOD_S) * PERIOD_S
            mean_speed = ramp(latch - 0.5 * PERIOD_S)
            assert abs(counter.read(t)[0] - mean_speed / SPEED_UNIT_MPS) <= 1.0, (phase, t)
    # the same instant, another phase: another window
    assert fed(ramp, 0.0).read(0.2031) != fed(ramp, 0.0089).read(0.2031)


def test_nothing_observed_reads_zero_and_a_bad_phase_is_refused():
    assert DsPicSpeedCounter().read(1.0) == (0, 0)
    with pytest.raises(ValueError, match="phase_s"):
        DsPicSpeedCounter(0.01)
