"""The global search over the latencies (``twin.fit.search``): the screening finds a latency
far from the start, and a second minimum within the noise is reported as such."""

from __future__ import annotations

import dataclasses

import numpy as np

from twin.fit.calibrate import calibrate
from twin.fit.search import rivals, wheel_profile

from .fit_fixtures import simulated_run


def test_a_long_link_latency_is_found_from_the_default_start():
    """Issue 22's set B: a 90 ms link fitted from the scenario's 10 ms. The screening (a
    first-order wheel, blind to the wheels' acceleration limit) lands within 20 ms, in the
    basin; the local fit from there recovers it within the dsPic's phase (+-5 ms)."""
    run = simulated_run(3, duration_s=4.0, link_s=0.09)
    profile, tau = wheel_profile([run], 0.002)
    assert abs(profile.best_s - 0.09) <= 0.02, profile.best_s
    assert profile.rivals == ()
    cost = np.asarray(profile.cost)
    assert cost[np.argmin(np.abs(np.asarray(profile.grid_s) - 0.01))] > 3 * cost.min()
    assert 0.001 <= tau <= 0.2
    result = calibrate([run], [run.raw_scenario], ("link.latency_s",))
    assert result.initial == (0.01,)
    assert abs(result.values[0] - 0.09) < 0.006, result.values
    assert abs(result.values[0] - 0.09) < 3 * result.std_errors[0]
    assert [p.key for p in result.profiles] == ["link.latency_s"]
    assert result.report()["profiles"]["link.latency_s"]["best_s"] == profile.best_s


def test_a_periodic_command_has_second_minima_within_the_noise():
    """A square wave of period 0.2 s looks the same shifted by a whole period: the wheel
    profile has minima 0.2 s apart that the data cannot tell apart."""
    run = simulated_run(4, duration_s=4.0, link_s=0.04)
    t = run.command_send_s
    square = np.where(np.floor((t - t[0]) / 0.1) % 2 == 0, 0.2, 0.4)
    rng = np.random.default_rng(1)
    noisy = [np.interp(run.reading_s - 0.05, t, square) + rng.normal(0, 0.03, t.size)
             for _ in range(2)]
    periodic = dataclasses.replace(run, command_left_mps=square, command_right_mps=square,
                                   reading_left_mps=noisy[0], reading_right_mps=noisy[1])
    profile, _ = wheel_profile([periodic], 0.002)
    values = [v for v, _ in profile.rivals]
    assert any(abs(abs(v - profile.best_s) - 0.2) < 0.01 for v in values), (profile.best_s,
                                                                               values)


def test_rivals_are_local_minima_within_the_threshold_and_apart():
    grid = np.arange(0.0, 0.1, 0.002)
    cost = 100 + 1e4 * np.minimum((grid - 0.02) ** 2, (grid - 0.07) ** 2 + 0.001)
    best, threshold, found = rivals(grid, cost, blocks=9)  # threshold 9 * 100 / 9 = 100
    assert abs(best - 0.02) < 1e-9 and threshold == 100.0
    assert [round(v, 3) for v, _ in found] == [0.07]
    best, _, found = rivals(grid, cost, blocks=180)  # 10 above, noise 5: not a rival
    assert found == ()
