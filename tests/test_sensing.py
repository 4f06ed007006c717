"""[ranging] and [estimator]: defaults, tuning rules, the old range_rate_clock key, and refusals."""

from __future__ import annotations

import math

import pytest

from twin.errors import ScenarioError
from twin.scenario import load_scenario, validate
from twin.scenario.sensing import NOISE_FLOOR_M

from .conftest import PAPER_MULTI


def load(**overrides):
    return load_scenario(PAPER_MULTI, overrides)


def test_defaults_are_mocap_and_the_paper_euler_difference():
    s = load()
    assert s.ranging.source == "mocap" and s.estimator.kind == "euler_loop"
    assert s.controller.range_rate_clock == "loop"
    assert s.resolved["ranging"] == {"source": "mocap"}
    assert s.resolved["estimator"] == {"kind": "euler_loop"}
    assert "range_rate_clock" not in s.resolved["controller"]


def test_old_clock_key_maps_to_the_euler_kinds():
    assert load(**{"controller.range_rate_clock": "frame"}).estimator.kind == "euler_stamp"
    assert load(**{"controller.range_rate_clock": "loop"}).estimator.kind == "euler_loop"
    s = load(**{"estimator.kind": "euler_stamp"})
    assert s.controller.range_rate_clock == "frame"  # what the compiled loop reads
    same = load(**{"estimator.kind": "euler_stamp", "controller.range_rate_clock": "frame"})
    assert same.estimator == s.estimator


@pytest.mark.parametrize(
    ("overrides", "key", "words"),
    [
        ({"controller.range_rate_clock": "stamp"}, "controller.range_rate_clock", "old name"),
        ({"controller.range_rate_clock": "frame", "estimator.kind": "kalman"},
         "controller.range_rate_clock", 'conflicts with estimator.kind = "kalman"'),
        ({"estimator.kind": "ekf"}, "estimator.kind", '"kalman"'),
        ({"ranging.source": "uwb"}, "ranging.source", '"radio"'),
        ({"ranging.noise_std_m": 0.05}, "ranging.noise_std_m",
         'only with ranging.source = "radio"'),
        ({"ranging.source": "radio", "ranging.rate_hz": 0.0}, "ranging.rate_hz", "(0, 1000]"),
        ({"ranging.source": "radio", "ranging.noise_std_m": -0.01}, "ranging.noise_std_m", ">= 0"),
        ({"ranging.source": "radio", "ranging.outlier_probability": 1.0},
         "ranging.outlier_probability", "[0, 1)"),
        ({"ranging.source": "radio", "ranging.loss_probability": -0.1},
         "ranging.loss_probability", "[0, 1)"),
        ({"ranging.source": "radio", "ranging.scale_error": 0.7}, "ranging.scale_error", "(-0.5"),
        ({"ranging.source": "radio", "ranging.outlier_mean_m": -1.0}, "ranging.outlier_mean_m",
         ">= 0"),
        ({"estimator.window_s": 0.3}, "estimator.window_s", 'only by kind "line_fit"'),
        ({"estimator.kind": "kalman", "estimator.window_s": 0.3}, "estimator.window_s", "line_fit"),
        ({"estimator.kind": "kalman", "estimator.accel_std_mps2": 0.0},
         "estimator.accel_std_mps2", "> 0"),
        ({"estimator.kind": "alpha_beta", "estimator.gate_sigma": -1.0}, "estimator.gate_sigma",
         ">= 0"),
        ({"ranging.source": "radio", "ranging.rate_hz": "fast"}, "ranging.rate_hz", "number"),
        ({"ranging.sorce": "radio"}, "ranging.sorce", "unknown key"),
    ],
)
def test_bad_values_name_the_key_the_value_and_the_rule(overrides, key, words):
    with pytest.raises(ScenarioError) as error:
        load(**overrides)
    assert error.value.key == key
    assert words in error.value.rule


def test_radio_defaults_and_filter_tuning_rules():
    s = load(**{"ranging.source": "radio", "ranging.noise_std_m": 0.02,
                "estimator.kind": "line_fit"})  # fmt: skip
    r, e = s.ranging, s.estimator
    assert (r.rate_hz, r.latency_s, r.outlier_probability, r.loss_probability) == (50, 0.005, 0, 0)
    V, r_d, f = s.robot.speed_mps, s.circles.desired_m, r.rate_hz
    assert e.noise_std_m == 0.02 and e.accel_std_mps2 == pytest.approx(V**2 / r_d)
    assert e.window_s == pytest.approx((72 * 0.02**2 / (f * e.accel_std_mps2**2)) ** 0.2)
    assert e.gate_sigma == 4.0 and e.sample_rate_hz == 50.0
    assert s.resolved["estimator"]["window_s"] == e.window_s  # scenario.toml keeps the tuning
    assert s.resolved["ranging"]["rate_hz"] == 50.0
    # the resolved scenario loads back to the same configuration
    again = validate(s.resolved)
    assert (again.ranging, again.estimator) == (s.ranging, s.estimator)


def test_tuning_on_mocap_range_and_the_noise_floor():
    s = load(**{"estimator.kind": "kalman"})
    assert s.estimator.noise_std_m == s.mocap.position_noise_m
    assert s.estimator.sample_rate_hz == min(s.mocap.rate_hz, s.controller.rate_hz)
    assert math.isnan(s.estimator.window_s) and "window_s" not in s.resolved["estimator"]
    clean = load(**{"ranging.source": "radio", "ranging.noise_std_m": 0.0,
                    "estimator.kind": "line_fit"})  # fmt: skip
    assert clean.estimator.noise_std_m == NOISE_FLOOR_M
    assert clean.estimator.window_s == pytest.approx(3 / 50)  # at least three readings
    given = load(**{"estimator.kind": "alpha_beta", "estimator.accel_std_mps2": 2.0,
                    "estimator.gate_sigma": 0.0, "estimator.noise_std_m": 0.01})  # fmt: skip
    assert (given.estimator.accel_std_mps2, given.estimator.gate_sigma) == (2.0, 0.0)
    assert given.estimator.noise_std_m == 0.01
