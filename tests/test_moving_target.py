"""A moving target in the offline twin: the MuJoCo body follows ``target_path``, every range is
relative to it, the summary measures the relative geometry, the compiled loop refuses it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.errors import ScenarioError
from twin.robot.physics import KheperaPhysics
from twin.scenario import load_scenario
from twin.scenario.streams import RunGenerators
from twin.scenario.target_motion import target_path
from twin.sim.ablation import TruthHistory
from twin.sim.compiled import glue as compiled_loop
from twin.sim.engine import engine_choice
from twin.sim.loop import run_scenario
from twin.sim.plant import Plant

from .conftest import PAPER_MULTI

SHORT = {"duration_s": 6.0}
STRAIGHT = {**SHORT, "target.motion": "constant_velocity", "target.speed_mps": 0.1,
            "target.heading_deg": 200.0}
WALK = {**SHORT, "target.motion": "random_walk", "target.speed_mps": 0.12,
        "target.heading_deg": 90.0, "target.turn_rate_max_radps": 1.5,
        "target.turn_interval_s": 0.5}


def _site_xy(physics: KheperaPhysics, site: int) -> tuple[float, float]:
    return tuple(physics.data.site_xpos[site][:2])


def _physics_following(path) -> KheperaPhysics:
    """A MuJoCo Khepera whose target body follows ``path``, the paper's circles about it."""
    physics = KheperaPhysics()
    physics.follow_target(path)
    physics.place_markers(path.position(0.0), 1.0, 0.7, 0.4)
    return physics


def test_the_mujoco_target_body_and_its_circles_follow_the_path():
    scenario = load_scenario(PAPER_MULTI, WALK)
    path = target_path(scenario)
    physics = _physics_following(path)
    physics.reset(1.0, 0.8, 0.0)
    assert physics.target_position() == pytest.approx(path.position(0.0))
    for _ in range(4):
        physics.step(250)
        h = path.position(physics.time_s)
        assert physics.target_position() == h
        assert tuple(physics.data.mocap_pos[physics.index.target_mocap][:2]) == h
        physics.step(1)  # mj_step's kinematics place the sites at the mocap body of the step
        for site in (physics.index.target, *physics.index.circles):
            assert _site_xy(physics, site) == pytest.approx(path.position(physics.time_s - 0.002),
                                                            abs=1e-12)
    assert math.dist(path.position(physics.time_s), path.position(0.0)) > 0.1


def test_mocap_frames_measure_the_target_body_at_their_capture_instant():
    scenario = load_scenario(PAPER_MULTI, {**STRAIGHT, "mocap.position_noise_m": 0.0})
    plant = Plant(scenario, RunGenerators.from_seed(scenario.seed))
    plant.advance_to(3_000_000_000)
    path = target_path(scenario)
    for n in (10, 150, 299):
        frame = plant.take_frame(n)
        assert frame.valid
        t = frame.capture_ns / 1e9
        assert (frame.target_x_m, frame.target_y_m) == pytest.approx(path.position(t), abs=1e-12)
    noisy = load_scenario(PAPER_MULTI, {**STRAIGHT, "mocap.position_noise_m": 0.002})
    plant = Plant(noisy, RunGenerators.from_seed(noisy.seed))
    plant.advance_to(3_000_000_000)
    errors = [plant.take_frame(n).target_x_m - path.position(n / 100.0)[0] for n in range(1, 300)]
    assert 0.0015 < float(np.std(errors)) < 0.0025  # the MoCap noise model, on the target body


def test_a_still_target_carries_no_target_measurement():
    scenario = load_scenario(PAPER_MULTI, SHORT)
    plant = Plant(scenario, RunGenerators.from_seed(scenario.seed))
    plant.advance_to(1_000_000_000)
    frame = plant.take_frame(50)
    assert frame.valid and math.isnan(frame.target_x_m) and math.isnan(frame.target_y_m)


def test_the_trace_range_bearing_and_rate_are_relative_to_the_moving_target():
    scenario = load_scenario(PAPER_MULTI, STRAIGHT)
    cols = run_scenario(scenario).trace.view()
    path = target_path(scenario)
    step_ns = scenario.physics.timestep_ns
    h = path.positions((cols["t_ns"] // step_ns * step_ns) / 1e9)
    np.testing.assert_allclose(cols["target_x_m"], h[:, 0], atol=1e-12)
    np.testing.assert_allclose(cols["target_y_m"], h[:, 1], atol=1e-12)
    dx, dy = cols["x_m"] - h[:, 0], cols["y_m"] - h[:, 1]
    np.testing.assert_allclose(cols["range_m"], np.hypot(dx, dy), atol=1e-12)
    fixed = np.hypot(cols["x_m"] - scenario.target.x_m, cols["y_m"] - scenario.target.y_m)
    assert np.max(np.abs(fixed - cols["range_m"])) > 0.3  # the target moved 0.6 m
    # the true range rate is the derivative of the relative range
    t, r = cols["t_s"], cols["range_m"]
    slope = np.gradient(r, t)[5:-5]
    assert np.max(np.abs(slope - cols["range_rate_true_mps"][5:-5])) < 0.03
    # the controller's range reading (MoCap on both bodies) follows the relative range
    meas = cols["range_meas_m"][np.isfinite(cols["range_meas_m"])]
    assert np.sqrt(np.mean((meas - r[-meas.size:]) ** 2)) < 0.01


def test_radio_readings_are_relative_to_the_moving_target():
    radio = {**STRAIGHT, "ranging.source": "radio", "ranging.noise_std_m": 0.0,
             "ranging.latency_s": 0.0, "ranging.rate_hz": 50.0}
    summary = run_scenario(load_scenario(PAPER_MULTI, radio)).summary
    assert summary["status"] == "ok"
    # every reading is |p - H| at its capture, at most one reading period old at a tick
    assert summary["range_error_rms_m"] < 0.6 * 0.02


def test_the_summary_measures_the_relative_geometry_and_the_targets_motion():
    scenario = load_scenario(PAPER_MULTI, STRAIGHT)
    result = run_scenario(scenario)
    s, cols = result.summary, result.trace.view()
    assert s["target"] == {"motion": "constant_velocity", "moving": True,
                           "max_speed_mps": pytest.approx(0.1),
                           "path_length_m": pytest.approx(0.6),
                           "max_speed_fraction_of_v": pytest.approx(0.1 / 0.6),
                           "final_xy_m": pytest.approx(list(target_path(scenario).position(6.0)))}
    assert s["min_range_m"] <= cols["range_m"].min() + 1e-12
    assert s["min_range_m"] > cols["range_m"].min() - 0.01
    window = cols["t_s"] >= cols["t_s"][-1] - scenario.summary.final_window_s
    assert s["final_range_m"] == pytest.approx(float(np.mean(cols["range_m"][window])))
    assert s["timing"]["engine"] == "python" and "target.motion" in s["timing"]["engine_reason"]


def test_a_still_target_runs_compiled_with_a_constant_target_column():
    scenario = load_scenario(PAPER_MULTI, SHORT)
    if not compiled_loop.available():
        pytest.skip("the compiled loop is not built")
    result = run_scenario(scenario, engine="compiled")
    cols = result.trace.view()
    assert result.summary["timing"]["engine"] == "compiled"
    assert np.all(cols["target_x_m"] == 0.0) and np.all(cols["target_y_m"] == 0.0)
    assert result.summary["target"]["moving"] is False
    python = run_scenario(scenario, engine="python").trace.view()
    for name in ("range_m", "range_rate_true_mps", "target_x_m", "x_m"):
        np.testing.assert_array_equal(python[name], cols[name])


@pytest.mark.parametrize("overrides", [STRAIGHT, WALK])
def test_the_compiled_loop_refuses_a_moving_target(overrides):
    scenario = load_scenario(PAPER_MULTI, overrides)
    assert not compiled_loop.supports(scenario)
    with pytest.raises(ScenarioError) as caught:
        engine_choice(scenario, "compiled")
    assert "target.motion" in str(caught.value)
    assert engine_choice(scenario, "auto").engine == "python"


def test_a_moving_target_run_is_deterministic():
    scenario = load_scenario(PAPER_MULTI, WALK)
    a, b = run_scenario(scenario), run_scenario(scenario)
    for name in ("x_m", "y_m", "range_m", "range_meas_m", "target_x_m", "turn_rate_cmd_radps"):
        np.testing.assert_array_equal(a.trace.view()[name], b.trace.view()[name])
    other = run_scenario(load_scenario(PAPER_MULTI, {**WALK, "seed": 9})).trace.view()
    assert not np.array_equal(other["target_x_m"], a.trace.view()["target_x_m"])


def test_the_ablations_truth_is_relative_to_the_moving_target():
    scenario = load_scenario(PAPER_MULTI, STRAIGHT)
    path = target_path(scenario)
    physics = _physics_following(path)
    physics.reset(1.0, 0.0, math.pi / 2, speed_mps=0.3)
    physics.set_wheel_speeds(0.3, 0.3)
    physics.step(1000)
    r, rdot = TruthHistory(physics, path).now(physics.time_s)
    x, y, _ = physics.pose()
    hx, hy = path.position(physics.time_s)
    assert r == pytest.approx(math.hypot(x - hx, y - hy), abs=1e-12)
    vx, vy = path.velocity(physics.time_s)
    # d/dt |p - H| with the robot moving along +y at about 0.3 m/s
    expected = ((x - hx) * (0.0 - vx) + (y - hy) * (0.3 - vy)) / r
    assert rdot == pytest.approx(expected, abs=0.01)


def test_constant_velocity_by_speed_and_heading():
    s = load_scenario(PAPER_MULTI, STRAIGHT)
    assert target_path(s).velocity(1.0) == pytest.approx(
        (0.1 * math.cos(math.radians(200.0)), 0.1 * math.sin(math.radians(200.0))))
    with pytest.raises(ScenarioError) as caught:
        load_scenario(PAPER_MULTI, {**STRAIGHT, "target.velocity_mps": [0.1, 0.0]})
    assert caught.value.key == "target.speed_mps" and "without target.velocity_mps" in str(
        caught.value)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(PAPER_MULTI, {**STRAIGHT, "target.speed_mps": 11.0})
    assert caught.value.key == "target.speed_mps"
    with pytest.raises(ScenarioError) as caught:
        load_scenario(PAPER_MULTI, {**SHORT, "target.motion": "constant_velocity",
                                    "target.speed_mps": 0.1})
    assert caught.value.key == "target.heading_deg" and "is required" in str(caught.value)
