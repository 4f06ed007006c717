"""The ideal reference model: the paper's results, exact crossings, and the lemmas as properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from twin.control import (
    DEFAULT_BARRIER_FLOOR,
    ParameterError,
    blf_turn_rate,
    eta,
    gain_k,
)
from twin.control.certificate import certify
from twin.control.phi import phi
from twin.control.reference import simulate_reference

from .test_laws import PAPER, R0, THETA0, V, paper_params, valid_circles


@pytest.fixture(scope="module")
def paper_runs():
    """The paper's two 150 s simulations (Sec. VI), kappa = 0.05 and 0.015, at dt = 1 ms."""
    return {
        kappa: simulate_reference("blf", PAPER, V, R0, THETA0, 150.0, delta=0.5, kappa=kappa)
        for kappa in (0.05, 0.015)
    }


def test_single_entry_case_enters_the_auxiliary_circle_exactly_once(paper_runs):
    assert paper_runs[0.05].aux_entries == 1


def test_multi_entry_case_enters_more_than_once(paper_runs):
    assert paper_runs[0.015].aux_entries > 1


@pytest.mark.parametrize("kappa", [0.05, 0.015])
def test_paper_runs_are_safe_and_converge(paper_runs, kappa):
    tr = paper_runs[kappa]
    cert = certify(PAPER, V, 0.5, kappa, R0, THETA0)
    assert tr.min_range_m > 0.4
    assert tr.min_range_m >= cert.guaranteed_min_range_m
    assert tr.turn_rate_radps[-1] == pytest.approx(-V / 1.0, abs=0.005)
    assert tr.t_s[-1] == 150.0
    assert tr.r_m[-1] == pytest.approx(1.0, abs=0.005)
    assert tr.theta_rad[-1] == pytest.approx(math.pi / 2, abs=0.01)
    assert np.all((tr.theta_rad > 0) & (tr.theta_rad < math.pi))
    assert np.max(np.abs(tr.turn_rate_radps)) <= cert.omega_bound_radps
    assert not tr.barrier_breach
    # each entry bearing meets the angle condition sin(theta_a) >= r_s / r_a (eq. condition_angle)
    assert np.all(np.sin(tr.entry_bearings_rad) >= 0.4 / 0.7)


def test_crossings_are_exact(paper_runs):
    """Each chord of C_a is straight, lasts 2 r_a cos(theta_a) / V, ends at bearing pi - theta_a."""
    tr = paper_runs[0.015]
    for t_e, t_x, th_a in zip(tr.entry_times_s, tr.exit_times_s, tr.entry_bearings_rad,
                              strict=True):
        assert t_x - t_e == pytest.approx(2 * 0.7 * math.cos(th_a) / V, rel=1e-12)
        inside = (tr.t_s > t_e) & (tr.t_s < t_x)
        assert tr.inside_aux[inside].all() and np.all(tr.turn_rate_radps[inside] == 0.0)
        assert np.all(tr.r_m[inside] < 0.7) and np.all(np.isnan(tr.eta[inside]))
        # inside, the robot moves on a straight line: every inside sample is collinear
        pts = np.column_stack([tr.x_m[inside], tr.y_m[inside]])
        d = pts[-1] - pts[0]
        normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        assert np.max(np.abs((pts - pts[0]) @ normal)) < 1e-12
        # closest approach r_a sin(theta_a) is the run's minimum for that pass
        assert np.min(tr.r_m[inside]) >= 0.7 * math.sin(th_a) - 1e-12
        # eta is the same on both sides of the chord (eta(r_a, theta) = eta(r_a, pi - theta))
        assert eta(0.7, th_a, PAPER) == pytest.approx(eta(0.7, math.pi - th_a, PAPER), abs=1e-14)
    assert tr.min_range_m == pytest.approx(0.7 * np.min(np.sin(tr.entry_bearings_rad)), rel=1e-12)
    outside = ~tr.inside_aux
    assert np.all(tr.r_m[outside] >= 0.7)
    assert ((tr.t_s[-1] - tr.t_s[0]) / 1e-3) == pytest.approx(tr.t_s.size - 1)


@pytest.mark.parametrize("kappa", [0.05, 0.015])
def test_eta_never_increases_outside_the_auxiliary_circle(paper_runs, kappa):
    tr = paper_runs[kappa]
    e = tr.eta[~tr.inside_aux]
    assert np.all(np.diff(e) <= 1e-12)
    assert e[0] == pytest.approx(0.4454, abs=5e-5) and e[-1] < 1e-4


def _cartesian(kappa: float, duration: float, dt: float) -> np.ndarray:
    """Independent check: the unicycle (eq. robot_model_cartesion), plain RK4, switch per stage."""
    p = paper_params(kappa)

    def f(s):
        x, y, psi = s
        r = math.hypot(x, y)
        theta = psi - math.atan2(-y, -x)
        omega = blf_turn_rate(r, theta, p).turn_rate_radps
        return np.array([V * math.cos(psi), V * math.sin(psi), omega])

    gamma0 = math.atan2(-0.8, -1.0)
    s = np.array([1.0, 0.8, THETA0 + gamma0])
    ranges = [R0]
    for _ in range(round(duration / dt)):
        a = f(s)
        b = f(s + 0.5 * dt * a)
        c = f(s + 0.5 * dt * b)
        d = f(s + dt * c)
        s = s + dt / 6 * (a + 2 * b + 2 * c + d)
        ranges.append(math.hypot(s[0], s[1]))
    return np.array(ranges)


def test_reference_agrees_with_an_independent_cartesian_integration():
    dt = 2e-4
    tr = simulate_reference("blf", PAPER, V, R0, THETA0, 6.0, delta=0.5, kappa=0.015, dt_s=dt,
                            gamma0_rad=math.atan2(-0.8, -1.0))
    cart = _cartesian(0.015, 6.0, dt)
    assert tr.aux_entries == 1  # the first pass happens within 6 s
    assert np.max(np.abs(tr.r_m - cart)) < 5e-4
    assert tr.x_m[0] == pytest.approx(1.0) and tr.y_m[0] == pytest.approx(0.8)


def test_coarse_steps_stay_close_to_a_fine_reference():
    """Accuracy of the default-ish grids against dt = 0.1 ms over the first multi-entry passes."""
    fine = simulate_reference("blf", PAPER, V, R0, THETA0, 12.0, delta=0.5, kappa=0.015,
                              dt_s=1e-4)
    coarse = simulate_reference("blf", PAPER, V, R0, THETA0, 12.0, delta=0.5, kappa=0.015,
                                dt_s=1e-2)
    assert coarse.aux_entries == fine.aux_entries == 2
    assert np.max(np.abs(coarse.r_m - fine.r_m[::100])) < 1e-4
    assert np.max(np.abs(coarse.entry_times_s - fine.entry_times_s)) < 1e-4


def test_ccw_trajectory_is_the_mirror_image_of_cw():
    kw = {"delta": 0.5, "kappa": 0.015, "dt_s": 5e-3}
    cw = simulate_reference("blf", PAPER, V, R0, THETA0, 20.0, **kw)
    ccw = simulate_reference("blf", PAPER, V, R0, 2 * math.pi - THETA0, 20.0, direction="ccw",
                             **kw)
    assert ccw.direction == "ccw" and ccw.aux_entries == cw.aux_entries
    np.testing.assert_allclose(ccw.r_m, cw.r_m, atol=1e-12)
    np.testing.assert_allclose(np.mod(-ccw.theta_rad, 2 * math.pi), cw.theta_rad, atol=1e-9)
    np.testing.assert_allclose(ccw.turn_rate_radps, -cw.turn_rate_radps, atol=1e-9)
    np.testing.assert_allclose(ccw.entry_times_s, cw.entry_times_s, atol=1e-12)


def test_cao_baseline_reference_runs_and_carries_no_eta():
    tr = simulate_reference("cao", PAPER, V, R0, THETA0, 60.0, dt_s=5e-3)
    assert np.all(np.isnan(tr.eta)) and not tr.barrier_breach
    assert tr.r_m[-1] == pytest.approx(1.0, abs=0.01)
    assert tr.turn_rate_radps[-1] == pytest.approx(-V, abs=0.01)
    k = gain_k(PAPER)
    assert np.max(np.abs(tr.turn_rate_radps)) <= 2 * k * V


def test_cao_dives_into_the_safety_circle_from_a_start_aimed_at_the_target():
    """Heading 9 deg off the target at r0 = r_d: Cao's law reaches r = 0.305 < r_s. That start is
    outside Theta (eta0 = 0.85 > delta), so the BLF law has no guarantee there either: the floored
    barrier is flagged and bounded, and here (observed, not a theorem) it still turns away."""
    cao = simulate_reference("cao", PAPER, V, 1.0, 0.155, 20.0, dt_s=2e-3)
    assert cao.min_range_m < 0.4
    assert not certify(PAPER, V, 0.5, 0.05, 1.0, 0.155).in_theta
    blf = simulate_reference("blf", PAPER, V, 1.0, 0.155, 20.0, delta=0.5, kappa=0.05, dt_s=2e-3)
    assert blf.barrier_breach
    floor_bound = V * (gain_k(PAPER) + 1 / 0.7) + 0.05 / (DEFAULT_BARRIER_FLOOR * 0.25)
    assert np.max(np.abs(blf.turn_rate_radps)) <= floor_bound
    assert blf.min_range_m > 0.4


def test_start_inside_the_auxiliary_circle_leaves_on_a_straight_line():
    tr = simulate_reference("blf", PAPER, V, 0.6, 1.2, 3.0, delta=0.5, kappa=0.05, dt_s=1e-3)
    assert tr.starts_inside and tr.inside_aux[0] and tr.aux_entries == 0
    assert tr.exit_times_s.size >= 1
    c, s = 0.6 * math.cos(1.2), 0.6 * math.sin(1.2)
    assert tr.exit_times_s[0] == pytest.approx((c + math.sqrt(0.49 - s * s)) / V, rel=1e-12)
    assert tr.min_range_m == pytest.approx(0.6 * math.sin(1.2), rel=1e-12)


def test_duration_not_a_multiple_of_dt_ends_exactly_at_duration():
    tr = simulate_reference("blf", PAPER, V, R0, THETA0, 1.0025, delta=0.5, kappa=0.05,
                            dt_s=0.01)
    assert tr.t_s[-1] == 1.0025 and tr.t_s.size == 102


def test_arrays_are_read_only():
    tr = simulate_reference("blf", PAPER, V, R0, THETA0, 0.1, delta=0.5, kappa=0.05)
    for a in (tr.t_s, tr.r_m, tr.theta_rad, tr.turn_rate_radps, tr.inside_aux, tr.eta,
              tr.entry_times_s):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"law": "pid"}, "law"),
        ({"delta": None}, "delta/kappa"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"duration_s": -1.0}, "duration_s"),
        ({"theta0_rad": math.nan}, "theta0_rad"),
        ({"direction": "up"}, "direction"),
        ({"kappa": -1.0}, "kappa"),
    ],
)
def test_bad_arguments_raise_parameter_error(kwargs, key):
    args = {"law": "blf", "circles": PAPER, "speed_mps": V, "r0_m": R0, "theta0_rad": THETA0,
            "duration_s": 1.0, "delta": 0.5, "kappa": 0.05, **kwargs}
    with pytest.raises(ParameterError) as info:
        simulate_reference(**args)
    assert info.value.key == key


# ----------------------------------------------------------------------------- lemmas as properties


@st.composite
def designs(draw):
    """Valid radii, a certified delta, kappa around the Theorem 6 threshold, a start in Theta."""
    circles = draw(valid_circles())
    r_d, r_a = circles.desired_m, circles.auxiliary_m
    Delta = certify(circles, 1.0, 0.1, 0.1, r_d, 1.0).Delta
    assume(Delta > 0.05)
    delta = draw(st.floats(0.2, 1.0)) * Delta
    r0 = r_a + draw(st.floats(0.0, 1.0)) * r_d
    phi0 = phi(r0, circles)
    assume(phi0 < 0.9 * delta)
    w = draw(st.floats(0.0, 0.9))
    eta0 = phi0 + w * (delta - phi0)
    s = 1.0 + phi0 - eta0
    theta0 = math.pi - math.asin(s) if draw(st.booleans()) else math.asin(s)
    speed = draw(st.floats(0.2, 1.5)) * r_d  # V / r_d in [0.2, 1.5] rad/s
    threshold = gain_k(circles) * speed * (delta**2 - eta0**2)  # Theorem 6
    proven = gain_k(circles) * speed * delta**2  # k V delta^2
    kappa = draw(st.floats(0.1, 1.5)) * draw(st.sampled_from([threshold, proven]))
    direction = draw(st.sampled_from(["cw", "ccw"]))
    return circles, speed, delta, kappa, r0, theta0, direction


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(designs())
def test_trajectories_started_in_theta_keep_the_papers_invariants(design):
    """Theorems 1-4 and 6 along the ideal closed loop, over random radii, gains and starts."""
    circles, speed, delta, kappa, r0, theta0, direction = design
    start = theta0 if direction == "cw" else 2 * math.pi - theta0
    cert = certify(circles, speed, delta, kappa, r0, start, direction)
    assert cert.certified or not cert.wheel_bound_fits, cert.reasons
    rate = cert.omega_bound_radps + speed / circles.safety_m
    dt = min(5e-3, 0.1 / rate)
    duration = 25.0 * circles.desired_m / speed
    tr = simulate_reference("blf", circles, speed, r0, start, duration, delta=delta,
                            kappa=kappa, direction=direction, dt_s=dt)
    theta_cw = tr.theta_rad if direction == "cw" else np.mod(-tr.theta_rad, 2 * math.pi)
    e = tr.eta[~tr.inside_aux]
    # 1e-9: q(r) = sqrt(r^2 - r_a^2) has an infinite slope at r_a, so RK4 steps that touch r_a
    # (a tangential start at r0 = r_a, say) are less accurate than the rest, even refined
    assert np.all(np.diff(e) <= 1e-9), "eta increased outside C_a"
    assert np.all((theta_cw > 0) & (theta_cw < math.pi)), "theta left (0, pi)"
    assert tr.min_range_m >= circles.safety_m, "entered the safety circle"
    assert tr.min_range_m >= cert.guaranteed_min_range_m - 1e-9
    # the floor acts from the start or never (delta^2 - eta^2 only grows)
    assert tr.barrier_breach is not cert.barrier_floor_inactive
    assert np.max(np.abs(tr.turn_rate_radps)) <= cert.omega_bound_radps * (1 + 1e-9)
    if cert.single_entry_proven:  # kappa >= k V delta^2 (not Theorem 6's threshold, see below)
        assert tr.aux_entries <= 1, "at most one entry"


@pytest.mark.parametrize(("delta", "r0", "theta0"), [(0.5, 1.6, 2.3), (0.56, 0.9, 0.5)])
def test_theorem_6_threshold_does_not_guarantee_a_single_entry(delta, r0, theta0):
    """Counterexamples to Theorem 6 as printed, with the paper's radii and certified designs:
    kappa just above k V delta^2 e^(-2 W0), yet two entries into C_a (see certificate.py)."""
    threshold = certify(PAPER, V, delta, 0.05, r0, theta0).kappa_threshold
    kappa = 1.001 * threshold
    cert = certify(PAPER, V, delta, kappa, r0, theta0)
    assert cert.certified and cert.theorem6_single_entry and not cert.single_entry_proven
    tr = simulate_reference("blf", PAPER, V, r0, theta0, 20.0, delta=delta, kappa=kappa,
                            dt_s=2e-3)
    assert tr.aux_entries == 2
    assert tr.min_range_m > 0.4  # still safe: Theorems 1-4 hold
    proven = simulate_reference("blf", PAPER, V, r0, theta0, 20.0, delta=delta,
                                kappa=cert.kappa_single_entry_proven, dt_s=2e-3)
    assert proven.aux_entries <= 1


def test_reference_for_a_scenario_file_starts_where_the_scenario_does():
    from twin.scenario import load_scenario
    from twin.scenario.design import blf_params_for, reference_for

    from .conftest import PAPER_SINGLE

    scenario = load_scenario(PAPER_SINGLE, {"duration_s": 5.0})
    tr = reference_for(scenario, dt_s=5e-3)
    assert tr.x_m[0] + scenario.target.x_m == pytest.approx(1.0)
    assert tr.y_m[0] + scenario.target.y_m == pytest.approx(0.8)
    assert tr.theta_rad[0] == pytest.approx(THETA0) and tr.aux_entries == 1
    p = blf_params_for(scenario)
    assert (p.delta, p.kappa, p.direction, p.speed_mps) == (0.5, 0.05, "cw", 0.6)
