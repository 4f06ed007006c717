"""``FitResult.misfit``: a fit whose wheel-speed residual stays above the measurement scale
says so, and says what to do."""

from __future__ import annotations

from twin.fit.calibrate import WHEEL_MISFIT_MPS, FitResult


def result(keys, wheel_after_mps):
    n = len(keys)
    return FitResult(keys=tuple(keys), initial=(0.0,) * n, values=(0.0,) * n,
                     std_errors=(1.0,) * n, identifiable=(False,) * n,
                     correlation=((1.0,) * n,) * n, before={"wheel_mps": 0.002},
                     after={"wheel_mps": wheel_after_mps}, cost_before=1.0, cost_after=1.0,
                     evaluations=1, samples=10, horizon_s=1.0)


def test_a_good_fit_has_no_misfit():
    assert result(["link.latency_s"], 0.2 * WHEEL_MISFIT_MPS).misfit is None
    assert result(["link.latency_s"], WHEEL_MISFIT_MPS).misfit is None  # at the limit


def test_a_misfit_names_the_actuator_keys_left_out_or_the_timing():
    alone = result(["mocap.latency_s"], 1.8e-3).misfit
    assert "1.80 mm/s" in alone
    assert "fit link.latency_s and robot_model.motor_time_constant_s too" in alone
    both = result(["link.latency_s", "robot_model.motor_time_constant_s"], 2.5e-3).misfit
    assert "command timing that jitters" in both and "fit " not in both.split(";")[1]
    assert result(["mocap.latency_s"], 1.8e-3).report()["misfit"] == alone
