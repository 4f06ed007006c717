"""The judgement of how well a fit pins a key down (``twin.fit.uncertainty``)."""

from __future__ import annotations

import math

import numpy as np

from twin.fit.uncertainty import judging_jacobian, judging_step, uncertainty

X = np.linspace(0.0, 1.0, 400)


def residuals(z: np.ndarray) -> np.ndarray:
    """Key 0 is sharp (a line's slope); key 1 only wiggles the residuals on a tiny scale
    (like MuJoCo's response to a 1e-4 step of a parameter the motion does not depend on);
    key 2 is flat on one side (a cliff above 1.05, nothing below)."""
    wiggle = 1e-3 * np.sin(2e4 * z[1]) * np.cos(7 * X)
    cliff = max(0.0, z[2] - 1.05) * 50 * X
    return (z[0] - 2.0) * X + wiggle + cliff + 1e-3 * np.cos(31 * X)


def test_the_judging_step_is_the_tolerance():
    assert judging_step(0.035, 0.01, 0.1) == 0.1 * 0.035
    assert judging_step(0.0, 0.01, 0.1) == 0.1 * 0.001  # a tenth of the scale near zero


def test_a_wiggling_key_looks_sharp_to_a_tiny_step_and_flat_to_the_judging_one():
    z = np.array([2.0, 1.0, 1.0])
    at = residuals(z)
    tiny = np.array([(residuals(z + h) - at) / 1e-6 for h in np.eye(3) * 1e-6]).T
    lower, upper = np.zeros(3), np.full(3, 3.0)
    judged = judging_jacobian(residuals, z, at, np.full(3, 0.1), lower, upper)
    assert np.linalg.norm(tiny[:, 1]) > 10.0  # the noise a 1e-6 step sees
    assert np.linalg.norm(judged[:, 1]) < 0.05 * np.linalg.norm(tiny[:, 1])
    assert np.allclose(judged[:, 0], X, atol=1e-9)  # a linear key: the same either way
    # The cliff is 0.05 above; the side below is flat, and that is the side kept.
    assert np.linalg.norm(judged[:, 2]) == 0.0


def test_only_the_side_inside_the_bounds_is_tried():
    calls = []

    def fun(z):
        calls.append(float(z[0]))
        return z[0] * X

    z = np.array([0.05])
    judging_jacobian(fun, z, fun(z), np.array([0.1]), np.zeros(1), np.ones(1))
    assert calls[1:] == [0.05 + 0.1]


def test_a_flat_key_is_unknown_and_the_others_are_still_judged():
    rng = np.random.default_rng(0)
    r = rng.normal(0.0, 0.01, X.size)
    jac = np.column_stack([X, np.zeros_like(X)])
    se, corr = uncertainty(jac, r, np.ones(2), np.arange(X.size) // 10)
    assert math.isinf(se[1]) and math.isnan(corr[1, 1])
    assert 0 < se[0] < 0.01 and corr[0, 0] == 1.0
