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


def test_the_segment_bootstrap_matches_the_spread_of_correlated_data():
    """y = 2 x + noise, where the noise of each of 40 segments shares a common part (errors
    within a replay segment grow together). Over 200 data sets, the mean bootstrap standard
    error is within 25 % of the estimate's actual spread, while the iid s^2 (X^T X)^-1 is
    several times too small."""
    from twin.fit.uncertainty import segment_bootstrap

    rng = np.random.default_rng(3)
    segments = np.repeat(np.arange(40), 25)
    x = rng.uniform(-1, 1, segments.size) + 0.5 * np.repeat(rng.normal(size=40), 25)
    estimates, boot, iid = [], [], []
    for _ in range(200):
        noise = (np.repeat(rng.normal(0, 0.3, 40), 25) * (1 + x)
                 + rng.normal(0, 0.05, segments.size))
        y = 2.0 * x + noise
        a = float(x @ y / (x @ x))
        r = a * x - y
        estimates.append(a)
        jac = x[:, None]
        boot.append(segment_bootstrap(jac, r, np.ones(1), segments, resamples=200, seed=1)[0])
        iid.append(math.sqrt(float(r @ r) / (x.size - 1) / float(x @ x)))
    spread = float(np.std(estimates))
    assert abs(np.mean(boot) / spread - 1.0) < 0.25, (np.mean(boot), spread)
    assert np.mean(iid) < 0.5 * spread


def test_the_bootstrap_needs_more_segments_than_keys():
    from twin.fit.uncertainty import segment_bootstrap

    se = segment_bootstrap(np.ones((6, 2)), np.ones(6), np.ones(2), np.array([0, 0, 1, 1, 2, 2]))
    assert np.all(np.isinf(se))
