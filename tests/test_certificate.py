"""The design certificate: the paper's numbers, Lemma 3, each condition's failure, eigenvalues."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twin.control import BLFParams, ParameterError, blf_turn_rate, gain_k
from twin.control.certificate import certify
from twin.control.circles import Circles
from twin.control.phi import phi

from .test_laws import PAPER, R0, THETA0, V, valid_circles

REQUIRED_KEYS = {
    "k", "Delta", "eta0", "W0", "kappa_threshold", "omega_bound_radps",
    "max_wheel_speed_bound_mps", "eigenvalues", "certified", "reasons",
}


def paper(kappa: float | None = 0.05, **kw):
    args = {"circles": PAPER, "speed_mps": V, "delta": 0.5, "kappa": kappa, "r0_m": R0,
            "theta0_rad": THETA0, **kw}
    return certify(**args)


@pytest.mark.parametrize("kappa", [0.05, 0.015])
def test_paper_scenarios_show_the_papers_numbers(kappa):
    cert = paper(kappa)
    assert round(cert.k, 4) == 1.4003
    assert round(cert.Delta, 4) == 0.5649
    assert round(cert.eta0, 4) == 0.4454
    assert round(cert.W0, 4) == 0.7891
    assert round(cert.kappa_threshold, 4) == 0.0433
    assert cert.certified and cert.reasons == ()
    assert cert.assumption_1_holds and cert.delta_within_Delta and cert.in_theta
    assert cert.theorem6_single_entry is (kappa == 0.05)
    assert cert.kappa_single_entry_proven == pytest.approx(cert.k * V * 0.25)
    assert not cert.single_entry_proven  # 0.05 < k V delta^2 = 0.21
    assert cert.entry_regime == (
        "at most one by Theorem 6 (not proven)" if kappa == 0.05 else "possibly several"
    )
    assert paper(0.25).entry_regime == "at most one"
    assert cert.equilibrium_turn_rate_radps == pytest.approx(-0.6)


def test_paper_certificate_fits_the_khepera_wheels():
    cert = paper(0.05)
    k, W0 = cert.k, cert.W0
    bound = V * (k + 1 / 0.7) + 0.05 * math.exp(2 * W0) / 0.25
    assert cert.omega_bound_radps == pytest.approx(bound, rel=1e-12)
    assert cert.max_wheel_speed_bound_mps == pytest.approx(V + 0.5 * bound * 0.1054, rel=1e-12)
    assert cert.max_wheel_speed_bound_mps < 0.8137 and cert.wheel_bound_fits


def test_kappa_threshold_is_k_v_delta2_exp_minus_2w0():
    cert = paper(0.05)
    assert cert.kappa_threshold == pytest.approx(
        cert.k * V * 0.25 * math.exp(-2 * cert.W0), rel=1e-12
    )


@settings(max_examples=300)
@given(valid_circles())
def test_delta_bound_is_between_zero_and_one_lemma_3(circles):
    cert = certify(circles, V, 0.1, 0.05, circles.desired_m, math.pi / 2)
    assert 0.0 < cert.Delta < 1.0
    # Delta = 1 + phi(r_a) - r_s/r_a (the proof of Theorem 2)
    phi_ra = phi(circles.auxiliary_m, circles)
    assert cert.Delta == pytest.approx(1 + phi_ra - circles.safety_m / circles.auxiliary_m,
                                       abs=1e-12)
    assert cert.phi_ra == pytest.approx(phi_ra, abs=1e-12)


@settings(max_examples=200)
@given(valid_circles(), st.floats(0.05, 1.0), st.floats(0.0, 0.95), st.booleans())
def test_any_start_in_theta_has_a_min_range_guarantee_above_r_s(circles, frac, w, obtuse):
    """r_a (1 + phi(r_a) - eta0) > r_s whenever eta0 < delta <= Delta (Theorems 1, 2)."""
    delta = frac * certify(circles, V, 0.1, 0.05, circles.desired_m, 1.0).Delta
    r0 = circles.desired_m
    s = 1.0 - w * delta  # eta0 = w delta at r0 = r_d
    theta0 = math.pi - math.asin(s) if obtuse else math.asin(s)
    cert = certify(circles, V, delta, 0.05, r0, theta0)
    assert cert.in_theta and cert.eta0 == pytest.approx(w * delta, abs=1e-12)
    assert cert.guaranteed_min_range_m > circles.safety_m


@pytest.mark.parametrize(
    ("circles", "failing"),
    [
        (Circles(0.7, 1.0, 0.4), "i"),  # r_a > r_d; (ii), (iii) hold
        (Circles(1.2, 0.7, 0.4), "ii"),  # r_d > r_s + r_a; (i), (iii) hold
        (Circles(1.0, 0.65, 0.45), "iii"),  # r_a^2 < r_d r_s; (i), (ii) hold
    ],
)
def test_each_condition_of_assumption_1_is_reported_separately(circles, failing):
    cert = certify(circles, V, 0.3, 0.05, 1.3, THETA0)
    holds = {c.name: c.holds for c in cert.assumption_1}
    assert [name for name, ok in holds.items() if not ok] == [failing]
    assert not cert.assumption_1_holds and not cert.certified
    reason = next(r for r in cert.reasons if r.startswith("Assumption 1"))
    assert f"({failing})" in reason and f"r_d = {circles.desired_m:g} m" in reason
    json.dumps(cert.to_dict(), allow_nan=False)  # undefined numbers (k for r_a > r_d) -> null


def test_delta_above_delta_bound_is_not_certified_and_says_why():
    cert = certify(PAPER, V, 0.6, 0.05, 1.0, math.pi / 2)
    assert not cert.delta_within_Delta and not cert.certified
    assert any("delta = 0.6 > Delta = 0.564893" in r for r in cert.reasons)


@pytest.mark.parametrize(
    ("r0", "theta0", "flag", "text"),
    [
        (0.65, math.pi / 2, "in_theta_range", "r0 = 0.65 m < r_a = 0.7 m"),
        (1.0, -0.3, "in_theta_bearing", "not in (0, 180) deg"),
        (1.0, math.pi, "in_theta_bearing", "180 deg"),
        (R0, math.radians(20.0), "in_theta_eta", "eta(0) = "),
    ],
)
def test_initial_condition_outside_theta_is_reported(r0, theta0, flag, text):
    cert = certify(PAPER, V, 0.5, 0.05, r0, theta0)
    assert not getattr(cert, flag) and not cert.in_theta and not cert.certified
    assert any(text in r and "outside Theta" in r for r in cert.reasons), cert.reasons


def test_wheel_bound_above_the_hardware_limit_is_not_certified():
    cert = paper(0.2)
    assert cert.max_wheel_speed_bound_mps > 0.8137 and not cert.wheel_bound_fits
    assert not cert.certified
    reason = next(r for r in cert.reasons if "wheel speed bound" in r)
    assert "0.8137 m/s" in reason and f"{cert.max_wheel_speed_bound_mps:.6g}" in reason
    assert paper(0.2, wheel_limit_mps=2.0).certified


def _closed_loop(r: float, theta: float, p: BLFParams) -> np.ndarray:
    omega = blf_turn_rate(r, theta, p).turn_rate_radps
    return np.array([-p.speed_mps * math.cos(theta), omega + p.speed_mps * math.sin(theta) / r])


@pytest.mark.parametrize(("kappa", "delta", "speed"), [(0.05, 0.5, 0.6), (0.015, 0.5, 0.6),
                                                       (2.0, 0.3, 0.2), (0.4, 0.55, 0.1)])
def test_eigenvalues_are_those_of_the_linearised_closed_loop(kappa, delta, speed):
    """Theorem 5, checked against a finite-difference Jacobian of the law at (r_d, pi/2)."""
    p = BLFParams(PAPER, speed, delta, kappa)
    h = 1e-6
    x0 = np.array([1.0, math.pi / 2])
    jac = np.column_stack([
        (_closed_loop(*(x0 + h * e), p) - _closed_loop(*(x0 - h * e), p)) / (2 * h)
        for e in np.eye(2)
    ])
    numeric = sorted(np.linalg.eigvals(jac), key=lambda z: (z.real, z.imag))
    cert = certify(PAPER, speed, delta, kappa, R0, THETA0)
    for got, want in zip(cert.eigenvalues, numeric, strict=True):
        assert got == pytest.approx(want, abs=1e-6)
    assert all(z.real < 0 for z in cert.eigenvalues)
    # The corrected closed form: (-kappa +- sqrt(kappa^2 - 4 k^2 V^2 delta^4)) / (2 delta^2)
    k = gain_k(PAPER)
    root = complex(kappa**2 - 4 * k**2 * speed**2 * delta**4) ** 0.5
    closed = sorted([(-kappa - root) / (2 * delta**2), (-kappa + root) / (2 * delta**2)],
                    key=lambda z: (z.real, z.imag))
    for got, want in zip(cert.eigenvalues, closed, strict=True):
        assert got == pytest.approx(want, abs=1e-12)


def test_papers_printed_eigenvalue_formula_differs_only_in_the_imaginary_part():
    cert = paper(0.05)
    for exact, printed in zip(cert.eigenvalues, cert.eigenvalues_paper_formula, strict=True):
        assert exact.real == pytest.approx(printed.real, abs=1e-12) == -0.1
    assert abs(cert.eigenvalues[1].imag) == pytest.approx(0.8342, abs=1e-4)
    assert abs(cert.eigenvalues_paper_formula[1].imag) == pytest.approx(1.6774, abs=1e-4)


def test_ccw_certificate_is_the_mirror_of_cw():
    cw, ccw = paper(0.05), paper(0.05, theta0_rad=2 * math.pi - THETA0, direction="ccw")
    assert ccw.theta0_cw_rad == pytest.approx(THETA0, abs=1e-12)
    for key in ("eta0", "W0", "kappa_threshold", "omega_bound_radps", "max_wheel_speed_bound_mps"):
        assert getattr(ccw, key) == pytest.approx(getattr(cw, key), rel=1e-12)
    assert ccw.certified and ccw.equilibrium_turn_rate_radps == pytest.approx(0.6)
    # the CW bearing of the paper is outside Theta for a counter-clockwise run
    assert not paper(0.05, direction="ccw").in_theta_bearing


def test_cao_law_is_reported_but_never_certified():
    cert = certify(PAPER, V, None, None, R0, THETA0, law="cao")
    assert not cert.certified
    assert any("no safety guarantee" in r for r in cert.reasons)
    k = gain_k(PAPER)
    assert cert.omega_bound_radps == pytest.approx(2 * k * V)
    assert cert.eigenvalues[0] == pytest.approx(k * V * complex(-0.5, -math.sqrt(3) / 2))
    assert cert.entry_regime == "not applicable (law cao)"
    assert cert.to_dict()["W0"] is None
    assert certify(PAPER, V, 0.5, 0.05, R0, THETA0, law="cao").eta0 == pytest.approx(0.4454,
                                                                                     abs=5e-5)


def test_to_dict_is_plain_json_with_the_documented_keys():
    d = paper(0.05).to_dict()
    assert d.keys() >= REQUIRED_KEYS
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    assert back["certified"] is True and back["reasons"] == []
    assert np.allclose(back["eigenvalues"], [[-0.1, -0.8341956], [-0.1, 0.8341956]], atol=1e-7)
    assert isinstance(back["assumption_1"], list) and back["assumption_1"][0]["name"] == "i"
    assert all(type(d[key]) is float for key in ("k", "Delta", "eta0", "W0", "kappa_threshold"))
    outside = certify(PAPER, V, 0.5, 0.05, R0, math.radians(20.0)).to_dict()
    assert outside["W0"] is None and outside["kappa_threshold"] is None
    json.dumps(outside, allow_nan=False)


def test_barrier_floor_activity_is_reported():
    assert paper(0.05).barrier_floor_inactive  # delta^2 - eta0^2 = 0.21 delta^2 > 0.05 delta^2
    assert not paper(0.05, barrier_floor=0.3).barrier_floor_inactive


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"speed_mps": 0.0}, "speed_mps"),
        ({"delta": -0.5}, "delta"),
        ({"kappa": math.nan}, "kappa"),
        ({"kappa": None}, "kappa"),
        ({"law": "pid"}, "law"),
        ({"direction": "sideways"}, "direction"),
        ({"r0_m": -1.0}, "r0_m"),
        ({"theta0_rad": math.inf}, "theta0_rad"),
        ({"circles": Circles(1.0, 0.7, -0.4)}, "circles.safety_m"),
    ],
)
def test_nonsense_inputs_raise_parameter_error_naming_the_field(kwargs, key):
    with pytest.raises(ParameterError) as info:
        paper(**{"kappa": 0.05, **kwargs})
    assert info.value.key == key
