"""The bearing theta and its one wrap to [0, 2 pi); eta written once (``eta_from_parts``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.control import TWO_PI, Circles, bearing_rad, eta, eta_from_parts, wrap_bearing
from twin.control.phi import phi
from twin.trace.geometry import frame_bearing

ANGLES = [0.0, -0.0, 1e-300, -1e-300, math.pi, -math.pi, TWO_PI, -TWO_PI, 7.5, -7.5, 1e6, -1e6,
          TWO_PI - 1e-16, -5e-17]


def test_wrap_bearing_is_in_0_2pi_and_the_same_floats_for_a_float_and_an_array():
    rng = np.random.default_rng(11)
    values = np.concatenate((ANGLES, rng.uniform(-50.0, 50.0, 2000)))
    wrapped = wrap_bearing(values)
    scalar = np.array([wrap_bearing(float(v)) for v in values])
    assert np.array_equal(wrapped.view(np.int64), scalar.view(np.int64))  # bit for bit, -0.0 too
    assert ((wrapped >= 0.0) & (wrapped <= TWO_PI)).all()  # 2 pi only by rounding of -tiny
    assert np.allclose(np.cos(wrapped), np.cos(values)) and np.allclose(np.sin(wrapped),
                                                                        np.sin(values))


@pytest.mark.parametrize(("heading", "x", "y", "expected"), [
    (math.pi / 2, 1.0, 0.0, 3 * math.pi / 2),  # LoS angle pi, heading +y: target on the right
    (math.pi, 1.0, 0.0, 0.0),  # heading straight at the target
    (0.0, 0.0, -1.0, 3 * math.pi / 2),
])
def test_bearing_rad_is_heading_minus_line_of_sight(heading, x, y, expected):
    assert bearing_rad(heading, x, y, 0.0, 0.0) == pytest.approx(expected)


def test_the_trace_and_the_controller_compute_the_same_bearing():
    rng = np.random.default_rng(2)
    x, y, yaw = (rng.uniform(-3.0, 3.0, 500) for _ in range(3))
    column = frame_bearing(x, y, yaw, 0.25, -0.5)
    one_by_one = [bearing_rad(a, b, c, 0.25, -0.5) for a, b, c in
                  zip(yaw.tolist(), x.tolist(), y.tolist(), strict=True)]
    assert column.tolist() == one_by_one


def test_eta_is_one_minus_sin_plus_phi_in_that_order():
    circles = Circles(1.0, 0.7, 0.4)
    r, theta = 1.3, 2.1
    assert eta(r, theta, circles) == eta_from_parts(math.sin(theta), phi(r, circles))
    assert eta_from_parts(math.sin(theta), phi(r, circles)) == (1.0 - math.sin(theta)) + phi(
        r, circles)
