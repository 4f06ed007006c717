"""The plotted set Theta agrees with the certificate's in_theta, in both directions."""

from __future__ import annotations

import numpy as np
import pytest

from twin.control.certificate import certify
from twin.control.circles import Circles
from twin.sweeps.theta import clockwise_bearing, theta_region

CIRCLES = Circles(1.0, 0.7, 0.4)


@pytest.mark.parametrize("direction", ["cw", "ccw"])
def test_region_sign_matches_the_certificate(direction):
    rng = np.random.default_rng(0)
    r = np.sort(rng.uniform(0.71, 2.3, 25))
    theta = np.sort(rng.uniform(0.01, 2 * np.pi - 0.01, 40))
    region = theta_region(CIRCLES, 0.5, r, np.asarray(clockwise_bearing(theta, direction)))
    for i, t in enumerate(theta):
        for j, rr in enumerate(r):
            cert = certify(CIRCLES, 0.6, 0.5, 0.015, float(rr), float(t), direction=direction)
            assert (region[i, j] < 0) == cert.in_theta, (rr, t)


def test_below_r_a_is_outside_and_marked_nan():
    region = theta_region(CIRCLES, 0.5, np.array([0.5, 0.69, 1.0]), np.array([np.pi / 2]))
    assert np.isnan(region[0, :2]).all() and region[0, 2] < 0


def test_paper_start_is_inside_and_clockwise_bearing_mirrors():
    theta0 = np.radians(38.0)
    assert theta_region(CIRCLES, 0.5, np.array([np.hypot(1.0, 0.8)]), np.array([theta0]))[0, 0] < 0
    assert clockwise_bearing(theta0, "cw") == theta0
    assert np.isclose(clockwise_bearing(theta0, "ccw"), 2 * np.pi - theta0)


def test_theta_membership_of_another_law_is_decided_from_its_start_and_delta():
    """A sweep row of ``blf_robust`` (or a user's law) is in Theta where its start is, not put
    outside because its certificate is not the paper's."""
    from twin.scenario import load_scenario
    from twin.sweeps.runs import law_certificate_fields, theta_membership

    base = "scenarios/paper_multi_entry.toml"
    inside = load_scenario(base, {"controller.law": "blf_robust"})
    assert theta_membership(inside) is True
    assert law_certificate_fields(inside)["in_theta"] is True
    behind = load_scenario(base, {"controller.law": "blf_robust", "robot.bearing_deg": -20.0})
    assert theta_membership(behind) is False
