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
