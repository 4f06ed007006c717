"""blf_robust: the BLF law with a chord guard (twin/control/blf_robust.py, docs/robust-law.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.control.blf import BLFParams, blf_range_only_scalar
from twin.control.blf_robust import (
    ARMED,
    GuardState,
    RobustBLFParams,
    chord_lower_bound,
    cos_upper_bound,
    guard_range_bound,
    robust_range_only_scalar,
    robust_true_bearing_scalar,
    sin_lower_bound,
    turn_budget_rad,
)
from twin.control.certificate_robust import SensorModel, kalata_gains, predict_errors
from twin.control.circles import Circles
from twin.errors import ParameterError, ScenarioError
from twin.scenario import load_scenario

from .conftest import PAPER_MULTI

CIRCLES = Circles(1.0, 0.7, 0.4)
V = 0.6
BLF = BLFParams(CIRCLES, V, 0.5, 0.015)
DEFAULT = RobustBLFParams(BLF)
ZERO = RobustBLFParams(BLF, range_error_m=0.0, rdot_error_mps=0.0, guard_margin_m=0.0)


def _robust(overrides=None):
    return load_scenario(PAPER_MULTI, {"controller.law": "blf_robust", **(overrides or {})})


# --- the maths -------------------------------------------------------------------------------


def test_the_bounds_bound_the_truth_for_any_error_within_eps():
    rng = np.random.default_rng(3)
    eps_r, eps_v = 0.15, 0.25
    for _ in range(2000):
        r, theta = rng.uniform(0.3, 2.0), rng.uniform(0.01, math.pi - 0.01)
        rdot = -V * math.cos(theta)
        r_hat = r + rng.uniform(-eps_r, eps_r)
        rdot_hat = float(np.clip(rdot + rng.uniform(-eps_v, eps_v), -V, V))
        s_lo = sin_lower_bound(rdot_hat, V, eps_v)
        assert s_lo <= math.sin(theta) + 1e-12
        assert cos_upper_bound(rdot_hat, V, eps_v) >= math.cos(theta) - 1e-12
        assert chord_lower_bound(r_hat, s_lo, eps_r) <= r * math.sin(theta) + 1e-12


def test_guard_range_bound_is_the_turn_circle_distance_minus_its_radius():
    """The robot at (0, 0) heading (cos a, sin a), target at (r, 0) on its line of sight, so the
    bearing theta = a; turning away (anticlockwise in the clockwise frame) about the centre
    rho (-sin a, cos a): the closest point of that circle to the target is D - rho."""
    rho = 0.2
    for r, theta in ((0.7, 0.0), (0.7, 0.4), (0.65, 1.2), (1.0, 0.1)):
        centre = rho * np.array([-math.sin(theta), math.cos(theta)])
        phi = np.linspace(0.0, 2 * math.pi, 20001)
        circle = centre + rho * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        closest = np.min(np.hypot(circle[:, 0] - r, circle[:, 1]))
        bound = guard_range_bound(r, r * math.sin(theta), rho)
        assert bound == pytest.approx(closest, abs=1e-6)


def test_turn_budget_brings_the_least_bearing_to_the_safe_bearing():
    level, r_lo = 0.45, 0.6
    for cos_hi in (1.0, 0.9, 0.5, 0.0, -0.3):
        budget = turn_budget_rad(cos_hi, level, r_lo)
        theta_lo = math.acos(cos_hi)
        assert budget == pytest.approx(max(0.0, math.asin(level / r_lo) - theta_lo))
    assert turn_budget_rad(1.0, 0.5, 0.4) == pytest.approx(math.pi / 2)  # r below the level


def test_with_zero_margins_it_is_the_paper_law_wherever_the_chord_keeps_r_s():
    """eps_r = eps_v = m_g = 0: outside C_a the same floats as blf_range_only_scalar; inside C_a
    Omega = 0 unless the straight chord r sin(theta) would pass under r_s."""
    for r in np.linspace(0.71, 2.0, 23):
        for rdot in np.linspace(-0.6, 0.6, 25):
            out = robust_range_only_scalar(float(r), float(rdot), 1.0, ARMED, ZERO)
            paper = blf_range_only_scalar(float(r), float(rdot), BLF)
            assert (out.turn_rate_radps, out.eta, out.barrier_breach) == (paper[0], paper[1],
                                                                          paper[3])
            assert not out.guard
    for r in np.linspace(0.41, 0.69, 8):
        for theta in np.linspace(0.05, math.pi - 0.05, 30):
            rdot = -V * math.cos(theta)
            out = robust_range_only_scalar(float(r), rdot, 1.0, ARMED, ZERO)
            breaching = rdot < 0 and r * math.sin(theta) < 0.4 - 1e-9
            assert out.guard == breaching
            assert out.turn_rate_radps == (3.0 if breaching else 0.0)


def test_the_guard_turns_for_its_budget_then_settles_then_rearms():
    r, rdot = 0.68, -0.55  # entering C_a at a shallow bearing
    out = robust_range_only_scalar(r, rdot, 10.0, ARMED, DEFAULT)
    assert out.guard and out.turn_rate_radps == 3.0 and out.state.mode == "turning"
    rho = V / 3.0
    p_lo = chord_lower_bound(r, sin_lower_bound(rdot, V, 0.25), 0.15)
    budget = turn_budget_rad(cos_upper_bound(rdot, V, 0.25), 0.45,
                             guard_range_bound(r - 0.15, p_lo, rho))
    assert out.state.turn_end_s == pytest.approx(10.0 + budget / 3.0)
    # still turning before the end, whatever the (lagging) estimate says now
    mid = robust_range_only_scalar(0.9, 0.5, out.state.turn_end_s - 1e-6, out.state, DEFAULT)
    assert mid.guard and mid.turn_rate_radps == 3.0
    # then straight while the estimate still says approaching, even outside C_a
    done = robust_range_only_scalar(0.9, -0.1, out.state.turn_end_s, out.state, DEFAULT)
    assert not done.guard and done.state.mode == "settling" and done.turn_rate_radps == 0.0
    # re-armed once the estimate says receding: the paper's law again
    back = robust_range_only_scalar(0.9, 0.1, out.state.turn_end_s + 1.0, done.state, DEFAULT)
    assert back.state == ARMED
    assert back.turn_rate_radps == blf_range_only_scalar(0.9, 0.1, BLF)[0]


def test_counter_clockwise_is_the_mirror_image():
    ccw = RobustBLFParams(BLFParams(CIRCLES, V, 0.5, 0.015, "ccw"))
    for r, rdot in ((0.68, -0.55), (1.2, 0.1), (0.6, 0.3)):
        a = robust_range_only_scalar(r, rdot, 0.0, ARMED, DEFAULT)
        b = robust_range_only_scalar(r, rdot, 0.0, ARMED, ccw)
        assert b.turn_rate_radps == -a.turn_rate_radps and b.guard == a.guard
    a = robust_true_bearing_scalar(0.68, 0.4, 0.0, ARMED, DEFAULT)
    b = robust_true_bearing_scalar(0.68, -0.4, 0.0, ARMED, ccw)
    assert a.guard and b.turn_rate_radps == -a.turn_rate_radps


@pytest.mark.parametrize(("key", "value"), [
    ("range_error_m", -0.1), ("rdot_error_mps", 0.6), ("rdot_error_mps", math.nan),
    ("guard_turn_rate_radps", 0.0), ("guard_margin_m", True),
])
def test_bad_params_name_the_field(key, value):
    with pytest.raises(ParameterError, match=key):
        RobustBLFParams(BLF, **{key: value})


def _unicycle(law_params, r0, theta0, delay_s=0.0, duration_s=4.0, dt=1e-3, rate_hz=50.0):
    """An exact-enough unicycle (1 ms Euler steps) with the law at rate_hz on the true (r, rdot)
    fed delay_s late; returns the closest approach [m]. Clockwise frame, target at the origin."""
    x, y, heading = r0, 0.0, math.pi + theta0  # line of sight robot -> target along -x
    history, state, omega, closest = [], ARMED, 0.0, r0
    every = round(1.0 / (rate_hz * dt))
    for k in range(round(duration_s / dt)):
        r = math.hypot(x, y)
        rdot = (x * V * math.cos(heading) + y * V * math.sin(heading)) / r
        history.append((r, rdot))
        if k % every == 0:
            lag = min(len(history) - 1, round(delay_s / dt))
            r_m, rdot_m = history[-1 - lag]
            out = robust_range_only_scalar(r_m, rdot_m, k * dt, state, law_params)
            omega, state = out.turn_rate_radps, out.state
        heading += omega * dt  # Omega > 0 (anticlockwise) raises theta
        x += V * math.cos(heading) * dt
        y += V * math.sin(heading) * dt
        closest = min(closest, math.hypot(x, y))
    return closest


def test_a_shallow_chord_that_breaches_r_s_is_turned_away_from():
    """Entering C_a at theta = 20 deg the paper's chord passes at 0.7 sin(20 deg) = 0.24 m; the
    unicycle frame is checked by the paper's law (guard off: eps = 0, level below the chord)."""
    off = RobustBLFParams(BLF, range_error_m=0.0, rdot_error_mps=0.0, guard_margin_m=0.0,
                          guard_turn_rate_radps=3.0)
    no_guard = RobustBLFParams(BLFParams(Circles(1.0, 0.7, 0.2), V, 0.5, 0.015),
                               range_error_m=0.0, rdot_error_mps=0.0, guard_margin_m=0.0)
    assert _unicycle(no_guard, 0.699, math.radians(20)) == pytest.approx(
        0.699 * math.sin(math.radians(20)), abs=0.002)
    assert _unicycle(off, 0.699, math.radians(20)) > 0.4
    for delay in (0.0, 0.2, 0.4):
        assert _unicycle(DEFAULT, 0.75, math.radians(20), delay_s=delay) > 0.4


# --- scenario keys ---------------------------------------------------------------------------


def test_scenario_keys_validate_with_clear_errors():
    assert _robust().controller.law == "blf_robust"
    with pytest.raises(ScenarioError, match=r"controller\.params\.gain.*not a key of law"):
        _robust({"controller.params.gain": 1.0})
    with pytest.raises(ScenarioError, match=r"controller\.params\.guard_margin_m.*number"):
        _robust({"controller.params.guard_margin_m": "wide"})
    with pytest.raises(ScenarioError, match=r"rdot_error_mps = 0\.7 must be in \[0, V\)"):
        _robust({"controller.params.rdot_error_mps": 0.7})
    with pytest.raises(ScenarioError, match=r'controller\.kappa.*required when law = "blf_robust"'):
        load_scenario(PAPER_MULTI, ['controller.law="blf_robust"', "unset:controller.kappa"])


def test_blf_still_refuses_params():
    with pytest.raises(ScenarioError, match="must be empty"):
        load_scenario(PAPER_MULTI, {"controller.params.guard_margin_m": 0.1})


# --- closed loop, compiled loop, certificate --------------------------------------------------


def test_a_short_closed_loop_run_guards_and_records_its_diagnostics():
    from twin.sim.loop import run_scenario

    result = run_scenario(_robust({"duration_s": 4.0}))  # the paper's start, in Theta
    s, cols = result.summary, result.trace.view()
    assert s["status"] == "ok" and s["timing"]["engine"] == "python"
    assert s["law"]["reference"] == "blf_robust" and s["law"]["diagnostics"] == ["guard",
                                                                                "chord_lo_m"]
    assert s["certificate"]["law"] == "blf_robust" and s["certificate"]["certified"] is True
    assert np.nanmax(cols["law_guard"]) == 1.0  # the guard turned (NaN before the first tick)
    assert s["min_range_m"] >= s["certificate"]["guaranteed_min_range_m"]


def test_the_compiled_loop_refuses_it():
    from twin.controller.controller import CircumnavigationController
    from twin.scenario.streams import RunGenerators
    from twin.sim.compiled.glue import covered, supports
    from twin.sim.plant import Plant

    scenario = _robust({"duration_s": 1.0})
    assert not supports(scenario)
    plant = Plant(scenario, RunGenerators.from_seed(scenario.seed))
    assert "RobustBLFLaw" in covered(CircumnavigationController(scenario), plant)


def test_certificate_states_what_is_proven_assumed_and_measured():
    from twin.scenario.design import robust_certificate_for

    cert = robust_certificate_for(_robust())
    assert cert.certified and cert.errors_within_bounds and cert.guard_bound_holds
    assert cert.guaranteed_min_range_m == pytest.approx(
        min(0.45, cert.turn_min_range_m) * math.sqrt(1 - (0.25 / 0.6) ** 2))
    assert cert.guaranteed_min_range_m >= 0.4
    assert any("predicted below, not proven" in a for a in cert.assumed)
    assert any("robust_ranging.toml" in m for m in cert.measured)
    noisy = robust_certificate_for(_robust({"ranging.source": "radio",
                                            "ranging.noise_std_m": 0.15,
                                            "estimator.kind": "kalman"}))
    assert not noisy.certified and not noisy.errors_within_bounds
    assert noisy.guard_bound_holds  # the conditional proof is the same; its premise is not
    assert noisy.predicted_rdot_error_mps > 0.25
    assert any("measured only" in reason for reason in noisy.reasons)
    outliers = robust_certificate_for(_robust({"ranging.source": "radio",
                                               "ranging.noise_std_m": 0.01,
                                               "ranging.outlier_probability": 0.1,
                                               "estimator.kind": "kalman"}))
    assert not outliers.certified
    assert any("outlier_probability" in reason for reason in outliers.reasons)
    tight = robust_certificate_for(_robust({"controller.params.rdot_error_mps": 0.4}))
    assert not tight.guard_bound_holds and not tight.certified
    from twin.api.certificates import check

    result = check(_robust())
    assert result.certified and result.certificate.law == "blf_robust"
    assert result.data["guard_bound_holds"] is True


def test_check_prints_the_robust_certificate(capsys):
    from twin.cli import main

    code = main(["check", str(PAPER_MULTI), "--set", 'controller.law="blf_robust"', "--set",
                 'ranging.source="radio"', "--set", "ranging.noise_std_m=0.15", "--set",
                 'estimator.kind="kalman"'])
    text = capsys.readouterr().out
    assert code == 1 and "NOT CERTIFIED" in text and "Measured, not proven" in text
    assert "guaranteed minimum range 0.4091 m" in text
    assert main(["check", str(PAPER_MULTI), "--set", 'controller.law="blf_robust"']) == 0
    assert "CERTIFIED (given the assumed error bounds" in capsys.readouterr().out


def test_the_error_model_matches_the_twin_filters():
    from twin.controller.alpha_beta import kalata_gains as twin_gains

    for lam in (1e-4, 0.00096, 0.0072, 0.1, 1.0):
        assert kalata_gains(lam) == pytest.approx(twin_gains(lam), rel=1e-12)
    pred = predict_errors(SensorModel("kalman", 0.15, 50.0, 0.005, accel_std_mps2=0.36))
    assert pred.rdot_lag_s == pytest.approx(0.908, abs=0.002)  # issue 26: 0.4 s already breaks
    assert GuardState().mode == "armed"
