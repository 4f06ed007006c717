"""Turn-rate laws: phi, eta, W, the BLF law in both forms, Cao's law, untrusted inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from twin.control import (
    DEFAULT_BARRIER_FLOOR,
    BLFParams,
    ParameterError,
    barrier_W,
    blf_turn_rate,
    blf_turn_rate_range_only,
    cao_turn_rate,
    cao_turn_rate_from_bearing,
    eta,
    gain_k,
)
from twin.control.circles import Circles
from twin.control.phi import phi
from twin.errors import NonFiniteInputError, ScenarioError

PAPER = Circles(1.0, 0.7, 0.4)
V = 0.6
R0 = math.hypot(1.0, 0.8)
THETA0 = math.radians(38.0)


def paper_params(kappa: float = 0.05, direction: str = "cw", **kw) -> BLFParams:
    return BLFParams(PAPER, V, 0.5, kappa, direction, **kw)


@st.composite
def valid_circles(draw) -> Circles:
    """Radii satisfying Assumption 1 strictly: r_a = a r_d, r_s in (r_d - r_a, r_a^2 / r_d)."""
    r_d = draw(st.floats(0.3, 3.0))
    a = draw(st.floats(0.63, 0.95))
    u = draw(st.floats(0.02, 0.98))
    s = (1.0 - a) + u * (a * a - (1.0 - a))
    circles = Circles(r_d, a * r_d, s * r_d)
    assert circles.satisfies_assumption_1()
    return circles


angles = st.floats(0.0, 2.0 * math.pi, exclude_max=True)


# ----------------------------------------------------------------------------- k, phi, eta, W


def test_gain_k_is_the_papers_value():
    assert gain_k(PAPER) == pytest.approx(1.4003, abs=5e-5)
    assert gain_k(PAPER) == pytest.approx(1.0 / math.sqrt(0.51), rel=1e-15)


def test_gain_k_refuses_radii_without_a_gain():
    with pytest.raises(ParameterError, match="r_d > r_a > 0"):
        gain_k(Circles(0.7, 1.0, 0.4))


@given(valid_circles(), st.floats(0.0, 5.0))
def test_phi_is_non_negative_beyond_r_a_and_zero_on_the_desired_circle(circles, x):
    r = circles.auxiliary_m + x * circles.desired_m
    assert phi(r, circles) >= -1e-15
    assert phi(circles.desired_m, circles) == pytest.approx(0.0, abs=1e-15)


@given(valid_circles(), st.floats(0.0, 3.0))
def test_closed_form_phi_equals_a_quadrature_of_its_integral(circles, x):
    """phi(r) = int_{r_d}^{r} [k sqrt(1 - r_a^2/s^2) - 1/s] ds, by Gauss-Legendre in s itself."""
    r_d, r_a, k = circles.desired_m, circles.auxiliary_m, gain_k(circles)
    r = r_a + x * r_d
    # The integrand has a square-root kink at r_a; s = sqrt(r_a^2 + u^2) makes it smooth in u.
    u_lo, u_hi = math.sqrt(r_d**2 - r_a**2), math.sqrt(r**2 - r_a**2)
    nodes, weights = np.polynomial.legendre.leggauss(60)
    u = 0.5 * (u_hi - u_lo) * nodes + 0.5 * (u_hi + u_lo)
    s = np.sqrt(r_a**2 + u**2)
    integrand = (k * np.sqrt(1.0 - r_a**2 / s**2) - 1.0 / s) * (u / s)  # ds = u/s du
    quadrature = 0.5 * (u_hi - u_lo) * np.sum(weights * integrand)
    assert phi(r, circles) == pytest.approx(quadrature, abs=1e-12)


def test_phi_is_nan_inside_the_auxiliary_circle():
    assert math.isnan(phi(0.5, PAPER))
    assert np.isnan(phi(np.array([0.5, 1.0]), PAPER)[0])


@given(valid_circles(), st.floats(0.01, math.pi - 0.01))
def test_eta_is_the_same_at_entry_and_exit_of_the_auxiliary_circle(circles, theta):
    r_a = circles.auxiliary_m
    assert eta(r_a, theta, circles) == pytest.approx(eta(r_a, math.pi - theta, circles), abs=1e-14)


@given(valid_circles(), st.floats(0.0, 4.0), angles)
def test_eta_is_non_negative_and_zero_only_at_the_equilibrium(circles, x, theta):
    r = circles.auxiliary_m + x * circles.desired_m
    assert eta(r, theta, circles) >= -1e-15
    assert eta(circles.desired_m, math.pi / 2, circles) == pytest.approx(0.0, abs=1e-15)


def test_eta_and_w_at_the_papers_initial_condition():
    e0 = eta(R0, THETA0, PAPER)
    assert e0 == pytest.approx(0.4454, abs=5e-5)
    assert barrier_W(e0, 0.5) == pytest.approx(0.7891, abs=5e-5)


def test_barrier_w_is_zero_at_zero_and_infinite_at_the_barrier():
    assert barrier_W(0.0, 0.5) == 0.0
    assert barrier_W(0.5, 0.5) == math.inf
    assert barrier_W(0.7, 0.5) == math.inf
    w = barrier_W(np.array([0.0, 0.3, 0.5, 0.9]), 0.5)
    assert w[0] == 0.0 and w[1] == pytest.approx(0.5 * math.log(0.25 / 0.16))
    assert np.all(np.isinf(w[2:]))


# ----------------------------------------------------------------------------- BLF law


def test_the_desired_circle_is_an_equilibrium_of_both_directions():
    """At (r_d, pi/2) CW turns at -V/r_d; at the mirror point (r_d, 3 pi/2) CCW turns at +V/r_d."""
    cw = blf_turn_rate(1.0, math.pi / 2, paper_params())
    ccw = blf_turn_rate(1.0, 1.5 * math.pi, paper_params(direction="ccw"))
    assert cw.turn_rate_radps == pytest.approx(-V, abs=1e-12)
    assert ccw.turn_rate_radps == pytest.approx(V, abs=1e-12)
    assert cw.eta == pytest.approx(0.0, abs=1e-15) and ccw.eta == pytest.approx(0.0, abs=1e-15)


def test_blf_law_matches_eq_control_written_out():
    r, theta, p = R0, THETA0, paper_params()
    k, e = gain_k(PAPER), eta(R0, THETA0, PAPER)
    expected = (V / r) * (1 - math.sin(theta)) - k * V * math.cos(math.asin(0.7 / r)) + (
        0.05 * math.cos(theta) / (0.25 - e**2)
    )
    assert blf_turn_rate(r, theta, p).turn_rate_radps == pytest.approx(expected, rel=1e-13)


@settings(max_examples=200)
@given(valid_circles(), st.floats(0.0, 3.0), st.floats(0.001, math.pi - 0.001),
       st.floats(0.05, 1.0), st.floats(0.01, 1.0), st.sampled_from(["cw", "ccw"]))
def test_range_only_and_true_bearing_forms_agree_where_theta_is_in_0_pi(
    circles, x, theta, speed, kappa, direction
):
    """rdot = -V cos(theta) fed to the range-only form gives the true-bearing form's output."""
    p = BLFParams(circles, speed, 0.5, kappa, direction)
    r = circles.auxiliary_m + x * circles.desired_m
    bearing = theta if direction == "cw" else 2.0 * math.pi - theta  # the CCW frame's (0, pi)
    a = blf_turn_rate(r, bearing, p)
    b = blf_turn_rate_range_only(r, -speed * math.cos(bearing), p)
    scale = 1.0 + abs(a.turn_rate_radps)
    assert b.turn_rate_radps == pytest.approx(a.turn_rate_radps, abs=1e-9 * scale)
    assert b.eta == pytest.approx(a.eta, abs=1e-9)
    if abs(0.25 - a.eta**2 - DEFAULT_BARRIER_FLOOR * 0.25) > 1e-9:  # not on the floor's edge
        assert a.barrier_breach == b.barrier_breach


@given(valid_circles(), st.floats(0.0, 3.0), st.floats(-20.0, 20.0))
def test_ccw_law_is_the_mirror_image_of_the_cw_law(circles, x, theta):
    r = circles.auxiliary_m + x * circles.desired_m
    cw, ccw = BLFParams(circles, V, 0.5, 0.05), BLFParams(circles, V, 0.5, 0.05, "ccw")
    assert blf_turn_rate(r, -theta, ccw).turn_rate_radps == pytest.approx(
        -blf_turn_rate(r, theta, cw).turn_rate_radps, rel=1e-12, abs=1e-12
    )
    rdot = -V * math.cos(theta)
    assert blf_turn_rate_range_only(r, rdot, ccw).turn_rate_radps == -(
        blf_turn_rate_range_only(r, rdot, cw).turn_rate_radps
    )


def test_bearing_is_wrapped():
    p = paper_params()
    a = blf_turn_rate(R0, THETA0, p).turn_rate_radps
    assert blf_turn_rate(R0, THETA0 + 6 * math.pi, p).turn_rate_radps == pytest.approx(a, rel=1e-12)
    assert blf_turn_rate(R0, THETA0 - 4 * math.pi, p).turn_rate_radps == pytest.approx(a, rel=1e-12)


@settings(max_examples=200)
@given(valid_circles(), st.floats(0.0, 1.5), st.floats(0.001, math.pi - 0.001),
       st.floats(0.01, 1.0))
def test_eta_decreases_at_the_rate_the_blf_proof_gives(circles, x, theta, kappa):
    """On the closed loop d(eta)/dt = -kappa cos^2(theta) / (delta^2 - eta^2) <= 0 (eq. eta_dot)."""
    delta = 0.9
    p = BLFParams(circles, V, delta, kappa)
    r = circles.auxiliary_m + (0.001 + x) * circles.desired_m
    e = eta(r, theta, circles)
    assume(delta**2 - e**2 > DEFAULT_BARRIER_FLOOR * delta**2)
    omega = blf_turn_rate(r, theta, p).turn_rate_radps
    rdot, thetadot = -V * math.cos(theta), omega + V * math.sin(theta) / r
    h = 1e-6
    d_r = (eta(r + h, theta, circles) - eta(r - h, theta, circles)) / (2 * h)
    d_theta = (eta(r, theta + h, circles) - eta(r, theta - h, circles)) / (2 * h)
    expected = -kappa * math.cos(theta) ** 2 / (delta**2 - e**2)
    assert d_r * rdot + d_theta * thetadot == pytest.approx(expected, abs=1e-6 * (1 + abs(omega)))


@given(valid_circles(), st.floats(0.0, 1.0), st.floats(0.0, 0.97), st.booleans(),
       st.floats(0.01, 1.0))
def test_turn_rate_obeys_theorem_1d_pointwise(circles, x, w, obtuse, kappa):
    """|Omega| <= V (k + 1/r_a) + kappa / (delta^2 - eta^2) wherever eta < delta."""
    delta = 0.9
    p = BLFParams(circles, V, delta, kappa)
    r = circles.auxiliary_m + x * circles.desired_m
    phi_r = phi(r, circles)
    assume(phi_r < delta)
    s = 1.0 - w * (delta - phi_r)  # eta = phi + w (delta - phi) < delta
    theta = math.pi - math.asin(s) if obtuse else math.asin(s)
    out = blf_turn_rate(r, theta, p)
    assert out.eta < delta
    gap = max(delta**2 - out.eta**2, DEFAULT_BARRIER_FLOOR * delta**2)
    bound = V * (gain_k(circles) + 1 / circles.auxiliary_m) + kappa / gap
    assert abs(out.turn_rate_radps) <= bound * (1 + 1e-12)


def test_zero_turn_rate_inside_the_auxiliary_circle():
    for out in (
        blf_turn_rate(0.69, 1.0, paper_params()),
        blf_turn_rate_range_only(0.3, -0.2, paper_params()),
        cao_turn_rate(0.5, 0.1, PAPER, V),
    ):
        assert out.turn_rate_radps == 0.0 and out.inside_aux and math.isnan(out.eta)
        assert not out.barrier_breach
    arr = blf_turn_rate(np.array([0.5, 0.7, 1.0]), np.array([1.0, 1.0, 1.0]), paper_params())
    assert arr.inside_aux.tolist() == [True, False, False]
    assert arr.turn_rate_radps[0] == 0.0 and arr.turn_rate_radps[1] != 0.0


# ----------------------------------------------------------------------------- untrusted inputs


@pytest.mark.parametrize("rdot", [0.6000001, 0.9, -0.75, 12.0])
def test_range_rate_beyond_speed_is_clipped_not_nan(rdot):
    p = paper_params()
    out = blf_turn_rate_range_only(1.1, rdot, p)
    at_limit = blf_turn_rate_range_only(1.1, math.copysign(V, rdot), p)
    assert math.isfinite(out.turn_rate_radps) and out.range_rate_clipped
    assert out.turn_rate_radps == at_limit.turn_rate_radps
    assert not at_limit.range_rate_clipped
    cao = cao_turn_rate(1.1, rdot, PAPER, V)
    assert cao.range_rate_clipped and cao.turn_rate_radps == cao_turn_rate(
        1.1, math.copysign(V, rdot), PAPER, V).turn_rate_radps
    arr = blf_turn_rate_range_only(np.array([1.1, 1.1]), np.array([rdot, 0.0]), p)
    assert arr.range_rate_clipped.tolist() == [True, False]
    assert np.all(np.isfinite(arr.turn_rate_radps))


def _without_barrier(r: float, theta: float, p: BLFParams) -> float:
    k = p.k
    return V / r * (1 - math.sin(theta)) - k * V * math.sqrt(r * r - 0.49) / r


@pytest.mark.parametrize("theta", [0.2, 0.5, 2.6, 3.0])
def test_barrier_breach_is_bounded_flagged_and_keeps_its_sign(theta):
    """eta >= delta (here: pointing at or away from the target) must not flip or blow up."""
    p = paper_params()
    r = 1.6
    out = blf_turn_rate(r, theta, p)
    assert out.eta >= 0.5 and out.barrier_breach
    barrier = out.turn_rate_radps - _without_barrier(r, theta, p)
    assert math.copysign(1.0, barrier) == math.copysign(1.0, math.cos(theta))
    assert abs(barrier) <= 0.05 / (DEFAULT_BARRIER_FLOOR * 0.25) * (1 + 1e-12)


def test_barrier_term_is_continuous_across_the_floor_and_across_eta_equal_delta():
    """Approaching eta = delta from inside Theta, the command saturates instead of diverging."""
    p = paper_params()
    thetas = np.linspace(0.9, 0.2, 2001)
    out = blf_turn_rate(np.full_like(thetas, 1.3), thetas, p)
    crossed = out.eta >= 0.5
    assert crossed.any() and (~crossed).any() and out.barrier_breach[crossed].all()
    assert np.all(np.isfinite(out.turn_rate_radps))
    assert np.max(np.abs(np.diff(out.turn_rate_radps))) < 0.2  # a sign flip would jump by ~8


def test_barrier_floor_is_a_documented_parameter():
    tight = paper_params(barrier_floor=0.5)
    out = blf_turn_rate(R0, THETA0, tight)  # delta^2 - eta0^2 = 0.21 delta^2 < 0.5 delta^2
    assert out.barrier_breach
    assert not blf_turn_rate(R0, THETA0, paper_params()).barrier_breach


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda p: blf_turn_rate(math.nan, 1.0, p), "r"),
        (lambda p: blf_turn_rate(1.0, math.inf, p), "theta"),
        (lambda p: blf_turn_rate_range_only(1.0, math.nan, p), "rdot"),
        (lambda p: blf_turn_rate_range_only(-math.inf, 0.0, p), "r"),
        (lambda p: blf_turn_rate(np.array([1.0, np.nan]), np.array([1.0, 1.0]), p), "r"),
        (lambda p: blf_turn_rate_range_only(np.ones(3), np.array([0.0, np.inf, 0.0]), p), "rdot"),
        (lambda p: cao_turn_rate(1.0, math.nan, PAPER, V), "rdot"),
        (lambda p: cao_turn_rate_from_bearing(1.0, math.nan, PAPER, V), "theta"),
        (lambda p: eta(1.0, math.nan, PAPER), "theta"),
        (lambda p: phi(math.inf, PAPER), "r"),
    ],
)
def test_non_finite_inputs_raise_a_specific_error_naming_the_input(call, name):
    with pytest.raises(NonFiniteInputError) as info:
        call(paper_params())
    assert info.value.name == name
    assert not math.isfinite(info.value.value)
    assert f"{name} = " in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"delta": -0.1}, "delta"),
        ({"delta": math.nan}, "delta"),
        ({"kappa": 0.0}, "kappa"),
        ({"speed_mps": -0.6}, "speed_mps"),
        ({"speed_mps": "fast"}, "speed_mps"),
        ({"direction": "up"}, "direction"),
        ({"barrier_floor": 1.5}, "barrier_floor"),
        ({"barrier_floor": 0.0}, "barrier_floor"),
        ({"circles": Circles(0.7, 1.0, 0.4)}, "circles"),
    ],
)
def test_blf_params_validate_each_field(kwargs, key):
    fields = {"circles": PAPER, "speed_mps": V, "delta": 0.5, "kappa": 0.05, **kwargs}
    with pytest.raises(ParameterError) as info:
        BLFParams(**fields)
    assert info.value.key == key
    assert isinstance(info.value, ScenarioError) and isinstance(info.value, ValueError)


def test_cao_refuses_unknown_direction_and_bad_speed():
    with pytest.raises(ParameterError, match="direction"):
        cao_turn_rate(1.0, 0.0, PAPER, V, "left")
    with pytest.raises(ParameterError, match="speed_mps"):
        cao_turn_rate(1.0, 0.0, PAPER, 0.0)


# ----------------------------------------------------------------------------- Cao et al.


def test_cao_law_matches_eq_control_old_and_its_equilibrium():
    k = gain_k(PAPER)
    rdot = -0.1
    expected = k * (-V * math.cos(math.asin(0.7 / 1.2)) - rdot)
    assert cao_turn_rate(1.2, rdot, PAPER, V).turn_rate_radps == pytest.approx(expected, rel=1e-13)
    assert cao_turn_rate(1.0, 0.0, PAPER, V).turn_rate_radps == pytest.approx(-V, abs=1e-12)
    assert cao_turn_rate(1.0, 0.0, PAPER, V, "ccw").turn_rate_radps == pytest.approx(V, abs=1e-12)


@given(st.floats(0.7, 3.0), angles, st.sampled_from(["cw", "ccw"]))
def test_cao_from_bearing_is_cao_fed_with_the_exact_range_rate(r, theta, direction):
    a = cao_turn_rate_from_bearing(r, theta, PAPER, V, direction)
    b = cao_turn_rate(r, -V * math.cos(theta), PAPER, V, direction)
    assert a.turn_rate_radps == b.turn_rate_radps and math.isnan(a.eta)
    assert not a.range_rate_clipped


# ----------------------------------------------------------------------------- scalar vs array


def test_scalar_fast_path_gives_exactly_the_array_result():
    rng = np.random.default_rng(7)
    r = rng.uniform(0.5, 3.0, 400)
    theta = rng.uniform(-7.0, 7.0, 400)
    rdot = rng.uniform(-0.8, 0.8, 400)
    for p in (paper_params(), paper_params(0.015, "ccw")):
        arr = blf_turn_rate(r, theta, p)
        arr_ro = blf_turn_rate_range_only(r, rdot, p)
        for i in range(r.size):
            one = blf_turn_rate(float(r[i]), float(theta[i]), p)
            one_ro = blf_turn_rate_range_only(float(r[i]), float(rdot[i]), p)
            for a, b in ((one, arr), (one_ro, arr_ro)):
                assert a.turn_rate_radps == b.turn_rate_radps[i]
                assert a.eta == b.eta[i] or (math.isnan(a.eta) and math.isnan(b.eta[i]))
                assert a.inside_aux == b.inside_aux[i]
                assert a.barrier_breach == b.barrier_breach[i]
                assert a.range_rate_clipped == b.range_rate_clipped[i]
                assert isinstance(a.inside_aux, np.bool_)
    cao_arr = cao_turn_rate(r, rdot, PAPER, V)
    for i in range(r.size):
        assert cao_turn_rate(float(r[i]), float(rdot[i]), PAPER, V).turn_rate_radps == (
            cao_arr.turn_rate_radps[i]
        )


def test_array_inputs_broadcast():
    out = blf_turn_rate(np.linspace(0.8, 2.0, 5)[:, None], np.linspace(0.1, 3.0, 4)[None, :],
                        paper_params())
    assert out.turn_rate_radps.shape == (5, 4) and out.barrier_breach.shape == (5, 4)
    assert out.range_rate_clipped.dtype == bool
