"""The standard errors of ``twin calibrate`` cover the truth: a fit over many simulated
recordings (offline MuJoCo, ``fit_fixtures.simulated_run``: the dsPic's ``E`` with a random
latch phase, MoCap noise, round-trip jitter), each against its hidden values.

What is checked: every recovered key within 3 standard errors of the truth, and the mean of the
squared z-scores within [0.1, 3] (standard errors neither too small, which would be the failure
the issue found, nor so large that they say nothing). 8 recordings of 3 s, two keys, H = 0.5 s
(5 segments each: the bootstrap needs more segments than keys); about 100 s on a loaded
2-core machine."""

from __future__ import annotations

import numpy as np
import pytest

from twin.fit.calibrate import calibrate

from .fit_fixtures import simulated_run

HIDDEN = {"link.latency_s": 0.04, "robot_model.wheel_radius_m": 0.0206}
RECORDINGS = 8


@pytest.fixture(scope="module")
def z_scores():
    keys = tuple(HIDDEN)
    out = []
    for seed in range(RECORDINGS):
        run = simulated_run(seed, duration_s=3.0, link_s=HIDDEN["link.latency_s"],
                            radius_m=HIDDEN["robot_model.wheel_radius_m"])
        result = calibrate([run], [run.raw_scenario], keys, horizon_s=0.5)
        out.append([(v - HIDDEN[k]) / se for k, v, se in
                    zip(keys, result.values, result.std_errors, strict=True)])
    return np.array(out)


def test_every_standard_error_covers_the_truth_within_3_sigma(z_scores):
    assert np.all(np.abs(z_scores) < 3.0), z_scores


def test_the_standard_errors_are_neither_too_small_nor_empty(z_scores):
    mean_square = np.mean(z_scores ** 2, axis=0)
    assert np.all((mean_square > 0.1) & (mean_square < 3.0)), mean_square
