"""``FitResult.misfit``: a fit whose wheel-speed residual stays above the measurement scale, or
whose cost has a second minimum within the noise, says so and names the likely cause from what
was measured (never a guess)."""

from __future__ import annotations

from twin.fit.calibrate import WHEEL_MISFIT_MPS, FitResult, Rival
from twin.fit.timing import Timing

STEADY = Timing(send_interval_s=0.02, send_jitter_s=0.0003, rtt_median_s=0.0004,
                rtt_p95_s=0.0006)
JITTERY = Timing(send_interval_s=0.02, send_jitter_s=0.0045, rtt_median_s=0.0004,
                 rtt_p95_s=0.031)


def result(keys, wheel_after_mps, identifiable=None, timing=STEADY, rivals=(), values=None):
    n = len(keys)
    return FitResult(keys=tuple(keys), initial=(0.0,) * n, values=values or (0.0,) * n,
                     std_errors=(1.0,) * n, identifiable=identifiable or (True,) * n,
                     correlation=((1.0,) * n,) * n, before={"wheel_mps": 0.002},
                     after={"wheel_mps": wheel_after_mps}, cost_before=1.0, cost_after=1.0,
                     evaluations=1, samples=10, horizon_s=1.0, timing=timing,
                     rivals=tuple(rivals), cost_noise=0.5)


def test_a_good_fit_has_no_misfit():
    assert result(["link.latency_s"], 0.2 * WHEEL_MISFIT_MPS).misfit is None
    assert result(["link.latency_s"], WHEEL_MISFIT_MPS).misfit is None  # at the limit


def test_the_actuator_keys_left_out_are_named():
    alone = result(["mocap.latency_s"], 1.8 * WHEEL_MISFIT_MPS).misfit
    assert f"{1800 * WHEEL_MISFIT_MPS:.2f} mm/s" in alone
    assert "fit link.latency_s and robot_model.motor_time_constant_s too" in alone
    assert result(["mocap.latency_s"], 1.8 * WHEEL_MISFIT_MPS).report()["misfit"] == alone


def test_measured_jitter_is_named_with_its_numbers_and_steady_timing_is_not_blamed():
    keys = ["link.latency_s", "robot_model.motor_time_constant_s"]
    jittery = result(keys, 2.5 * WHEEL_MISFIT_MPS, timing=JITTERY).misfit
    assert "jittered as measured" in jittery and "4.50 ms (sd)" in jittery
    assert "95th percentile 31.0 ms" in jittery
    steady = result(keys, 2.5 * WHEEL_MISFIT_MPS).misfit
    assert "jittered" not in steady and "timing was regular as measured" in steady
    assert "neither a second minimum, nor a key left out, nor timing jitter was measured" in steady


def test_a_key_that_is_not_identifiable_is_named():
    text = result(["link.latency_s", "robot_model.tyre_friction"], 2 * WHEEL_MISFIT_MPS,
                  identifiable=(True, False)).misfit
    assert "not identifiable: robot_model.tyre_friction" in text


def test_a_second_minimum_within_the_noise_is_reported_even_when_the_wheels_fit():
    keys = ["link.latency_s"]
    near = Rival(start=(0.25,), values=(0.24,), cost=1.2)  # cost_after 1.0, noise 0.5
    far = Rival(start=(0.25,), values=(0.24,), cost=3.0)
    same = Rival(start=(0.05,), values=(0.062,), cost=1.1)  # ended in the best minimum
    text = result(keys, 0.5 * WHEEL_MISFIT_MPS, rivals=[near], values=(0.06,)).misfit
    assert "second minimum within the noise at link.latency_s = 0.24" in text
    assert result(keys, 0.5 * WHEEL_MISFIT_MPS, rivals=[far], values=(0.06,)).misfit is None
    assert result(keys, 0.5 * WHEEL_MISFIT_MPS, rivals=[same], values=(0.06,)).misfit is None
