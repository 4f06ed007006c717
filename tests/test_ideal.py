"""``ideal = true`` (issue 26): ideal sensing and actuation against the exact unicycle integrator.

The done-when: with ``ideal = true`` the paper's law, Cao et al.'s baseline and a user's law
match ``twin.control.unicycle`` (the law through the law interface, exact range and range rate,
Omega held between ticks) within 1 cm in position over the run and in closest approach, from
saturated head-on starts too; the same starts with ideal sensing alone do not.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from twin.cli import main
from twin.control.inputs import ParameterError
from twin.control.unicycle import arc_min_range, arc_step, integrate_unicycle
from twin.errors import ScenarioError
from twin.paths import REPO_ROOT
from twin.robot.drive import exact_wheels, unicycle_to_wheels
from twin.robot.hardware import MAX_WHEEL_SPEED_MPS, WHEEL_BASE_M
from twin.robot.physics import KheperaPhysics
from twin.scenario import load_scenario
from twin.scenario.ideal import IDEAL_KEYS, exact_unicycle
from twin.sim.loop import run_scenario

SCENARIOS = REPO_ROOT / "scenarios"
EXAMPLES = REPO_ROOT / "examples" / "laws"
HEAD_ON_BLF = SCENARIOS / "blf_head_on.toml"
HEAD_ON_CAO = SCENARIOS / "baseline_cao_head_on.toml"
CBF_AGILE = {"controller.law": "cbf_filter:CBFFilter", "controller.params.omega_max_radps": 8.0}
"""The examples' CBF filter over Cao's law, allowed 8 rad/s: from the head-on start it asks
for 6.35 rad/s, wheels at 0.6 + 6.35 x 0.0527 = 0.935 m/s, beyond the 0.814 m/s clamp."""
TOL_M = 0.01
SENSING_ONLY = {
    "physics.timestep_s": 0.001, "mocap.rate_hz": 200.0, "controller.rate_hz": 200.0,
    "mocap.latency_s": 0.0, "link.latency_s": 0.0, "controller.jitter_s": 0.0,
    "mocap.position_noise_m": 0.0, "mocap.yaw_noise_deg": 0.0, "estimator.kind": "euler_stamp",
}
"""What "ideal" meant before the key: ideal sensing, with the real wheels (the contrast)."""


@pytest.fixture
def on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


def _twin_against_exact(scenario):
    """(max position error [m], twin closest approach [m], exact closest approach [m], run)."""
    result = run_scenario(scenario)
    c = result.trace.view()
    ref = exact_unicycle(scenario, c["t_s"])
    error = np.hypot(c["x_m"] - ref.x_m, c["y_m"] - ref.y_m)
    return float(error.max()), result.summary["min_range_m"], ref.min_range_m, result


# --- the done-when ---------------------------------------------------------------------------

CASES = {
    "blf_head_on": (HEAD_ON_BLF, {}),
    "cao_head_on": (HEAD_ON_CAO, {}),
    "user_cbf_head_on_saturated": (HEAD_ON_CAO, CBF_AGILE),
}


@pytest.mark.parametrize("case", list(CASES))
def test_ideal_twin_matches_the_exact_unicycle_within_1_cm(case, on_path):
    path, changes = CASES[case]
    scenario = load_scenario(path, {**changes, "ideal": True})
    assert scenario.ideal and scenario.duration_s == 60.0
    error, closest_twin, closest_exact, result = _twin_against_exact(scenario)
    assert error < TOL_M, f"max position error {error:.4f} m"
    assert closest_twin == pytest.approx(closest_exact, abs=TOL_M)
    assert result.summary["timing"]["engine"] == "python"
    c = result.trace.view()
    assert not c["saturated"].any()  # exact wheel speeds: nothing clamps


def test_the_saturated_start_is_saturated_and_far_off_without_ideal_actuation(on_path):
    """The contrast: ideal sensing alone (the real wheels' clamp and acceleration limit) puts
    the same user's-law start more than 2 cm off the exact unicycle."""
    scenario = load_scenario(HEAD_ON_CAO, {**CBF_AGILE, **SENSING_ONLY})
    error, *_, result = _twin_against_exact(scenario)
    assert result.trace.view()["saturated"].sum() > 0
    assert error > 2 * TOL_M


def test_the_compiled_loop_refuses_ideal_and_the_summary_says_why():
    scenario = load_scenario(HEAD_ON_BLF, {"ideal": True, "duration_s": 1.0})
    timing = run_scenario(scenario).summary["timing"]
    assert timing["engine"] == "python"
    assert "ideal = false" in timing["engine_reason"]
    assert "ideal true" in timing["engine_reason"]
    with pytest.raises(ScenarioError, match="ideal true"):  # refused before any work
        run_scenario(scenario, engine="compiled")


# --- the key ---------------------------------------------------------------------------------


def test_set_ideal_true_fills_the_ideal_keys_and_absent_changes_nothing():
    plain = load_scenario(HEAD_ON_BLF)
    assert not plain.ideal and "ideal" not in plain.resolved
    s = load_scenario(HEAD_ON_BLF, ["ideal=true"])
    assert s.ideal and s.resolved["ideal"] is True
    for dotted, value in IDEAL_KEYS.items():
        section, _, key = dotted.rpartition(".")
        assert s.resolved[section][key] == value, dotted
    assert (s.physics.timestep_s, s.controller.rate_hz, s.mocap.rate_hz) == (0.001, 200.0, 200.0)
    assert s.estimator.kind == "euler_stamp" and s.link.latency_s == 0.0


@pytest.mark.parametrize("key, value", [
    ("mocap.position_noise_m", 0.01), ("link.latency_s", 0.02), ("controller.rate_hz", 50.0),
    ("estimator.kind", "kalman"), ("controller.range_rate_clock", "loop"),
    ("robot.start_from_rest", True), ("robot_model.wheel_accel_limit_radps2", 500.0),
])
def test_a_key_that_contradicts_ideal_is_an_error_naming_both(key, value):
    with pytest.raises(ScenarioError) as caught:
        load_scenario(HEAD_ON_BLF, {"ideal": True, key: value})
    assert caught.value.key == key and caught.value.value == value
    assert "ideal = true" in caught.value.rule


def test_a_key_given_with_the_value_ideal_sets_is_allowed():
    s = load_scenario(HEAD_ON_BLF, {"ideal": True, "mocap.latency_s": 0, "link.latency_s": 0.0,
                                    "controller.range_rate_clock": "frame",
                                    "robot_model.mass_kg": 0.54})
    assert s.ideal and s.estimator.kind == "euler_stamp"


def test_the_cli_refuses_a_contradiction_in_one_line_exit_2_before_any_work(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", str(HEAD_ON_BLF), "--out", str(out), "--quiet", "--set", "ideal=true",
                 "--set", "mocap.position_noise_m=0.01"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and not out.exists()
    assert "mocap.position_noise_m" in err[0] and "ideal = true" in err[0]


def test_a_section_that_is_not_a_table_is_the_usual_error():
    from twin.scenario import read_toml, validate

    raw = {**read_toml(HEAD_ON_BLF), "ideal": True, "link": 5}
    with pytest.raises(ScenarioError) as caught:
        validate(raw)
    assert caught.value.key == "link" and "table" in caught.value.rule


def test_same_ideal_scenario_same_numbers():
    s = load_scenario(HEAD_ON_CAO, {"ideal": True, "duration_s": 3.0})
    a, b = run_scenario(s).trace.view(), run_scenario(s).trace.view()
    for name in ("x_m", "y_m", "heading_rad", "turn_rate_cmd_radps", "wheel_left_mps"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_replace_turns_ideal_on_and_off():
    plain = load_scenario(HEAD_ON_BLF)
    on = plain.replace(ideal=True)
    assert on == load_scenario(HEAD_ON_BLF, ["ideal=true"])
    off = on.replace(ideal=False)
    assert not off.ideal and off.mocap == plain.mocap and off.physics == plain.physics
    assert off.estimator == plain.estimator
    assert on.replace(ideal=None) == off  # --unset ideal: as ideal = false


def test_the_resolved_ideal_scenario_loads_again(tmp_path):
    import tomli_w

    from twin.scenario import scenario_to_dict

    s = load_scenario(HEAD_ON_BLF, ["ideal=true"])
    path = tmp_path / "resolved.toml"
    path.write_bytes(tomli_w.dumps(scenario_to_dict(s)).encode())
    assert load_scenario(path) == dataclasses.replace(s, source=str(path))


# --- ideal actuation -------------------------------------------------------------------------


def test_exact_wheels_are_v_plus_minus_omega_half_track_without_units_or_clamp():
    cmd = exact_wheels(0.6, 8.0)
    assert cmd.left_mps == 0.6 - 4.0 * WHEEL_BASE_M and cmd.right_mps == 0.6 + 4.0 * WHEEL_BASE_M
    assert cmd.right_mps > MAX_WHEEL_SPEED_MPS and not cmd.saturated
    assert unicycle_to_wheels(0.6, 8.0).saturated


def _after_turn_rate_step(ideal: bool, omega: float, speed: float = 0.6, t_s: float = 0.5):
    """(heading error [rad], position error [m]) t_s after a step from straight rolling at V to
    Omega, against the exact arc."""
    physics = KheperaPhysics(0.001, ideal=ideal)
    physics.reset(0.0, 0.0, 0.0, speed)
    half = 0.5 * omega * WHEEL_BASE_M
    physics.set_wheel_speeds(speed - half, speed + half)
    physics.step(round(t_s / 0.001))
    x, y, psi = physics.pose()
    ex, ey, epsi = arc_step(0.0, 0.0, 0.0, speed, omega, t_s)
    return math.remainder(psi - epsi, 2 * math.pi), math.hypot(x - ex, y - ey)


def test_ideal_physics_follows_a_turn_rate_step_without_slip_or_acceleration_limit():
    """Measured: a 3 rad/s step at 0.6 m/s leaves the real wheels 81 mrad behind (acceleration
    limit, tyre slip at friction 1); ideal actuation 0.42 mrad and 0.29 mm after 0.5 s."""
    real_heading, real_position = _after_turn_rate_step(False, 3.0)
    ideal_heading, ideal_position = _after_turn_rate_step(True, 3.0)
    assert real_heading < -0.05 and real_position > 0.01
    assert abs(ideal_heading) < 1e-3 and ideal_position < 5e-4


def test_ideal_physics_has_no_speed_clamp():
    physics = KheperaPhysics(0.001, ideal=True)
    assert physics.max_wheel_speed_mps == math.inf
    physics.reset(0.0, 0.0, 0.0, 1.2)
    physics.set_wheel_speeds(1.2, 1.2)
    physics.step(1000)
    assert physics.wheel_speeds() == pytest.approx((1.2, 1.2), rel=1e-3)
    assert physics.pose()[0] == pytest.approx(1.2, rel=1e-3)
    assert KheperaPhysics(0.001).max_wheel_speed_mps == pytest.approx(MAX_WHEEL_SPEED_MPS)


# --- the exact unicycle ----------------------------------------------------------------------


@pytest.mark.parametrize("omega", [2.0, -0.7, 1e-3, 1e-9, 0.0])
def test_arc_step_is_the_closed_form(omega):
    x, y, psi, V, h = 0.3, -0.2, 0.9, 0.6, 0.37
    got = arc_step(x, y, psi, V, omega, h)
    if abs(omega) < 1e-6:  # the closed form cancels here; the straight line is exact to 1e-17 m
        want = (x + V * h * math.cos(psi), y + V * h * math.sin(psi), psi)
    else:
        want = (x + V / omega * (math.sin(psi + omega * h) - math.sin(psi)),
                y - V / omega * (math.cos(psi + omega * h) - math.cos(psi)), psi + omega * h)
    assert got == pytest.approx(want, abs=1e-12 if abs(omega) >= 1e-6 else 1e-9)


def test_arc_min_range_agrees_with_dense_sampling():
    rng = np.random.default_rng(26)
    for _ in range(200):
        x, y = rng.uniform(-1.5, 1.5, 2)
        psi, omega = rng.uniform(-math.pi, math.pi), rng.uniform(-6.0, 6.0)
        h, V = rng.uniform(0.01, 2.0), rng.uniform(0.1, 1.0)
        got, when = arc_min_range(x, y, psi, V, omega, h, 0.0, 0.0)
        samples = [arc_step(x, y, psi, V, omega, t) for t in np.linspace(0.0, h, 4001)]
        dense = min(math.hypot(px, py) for px, py, _ in samples)
        assert dense - 1e-4 <= got <= dense + 1e-12
        px, py, _ = arc_step(x, y, psi, V, omega, when)
        assert math.hypot(px, py) == pytest.approx(got, abs=1e-12)


def test_a_constant_turn_rate_closes_its_circle_and_finds_its_closest_point():
    V, omega = 0.5, 1.0  # circle of radius 0.5 about (0, 0.5); target at (0, 2): closest 1.0
    period = 2 * math.pi / omega
    run = integrate_unicycle(lambda m: omega, (0.0, 0.0, 0.0), V, np.arange(0, period, 0.05),
                             period, target_xy=(0.0, 2.0))
    assert run.x_m[0] == 0.0 and run.range_m[0] == 2.0
    assert run.min_range_m == pytest.approx(1.0, abs=1e-12)
    assert run.min_range_t_s == pytest.approx(period / 2, abs=1e-9)
    assert run.range_rate_mps[0] == pytest.approx(0.0, abs=1e-12)  # moving across the LoS
    assert not run.x_m.flags.writeable
    end = arc_step(run.x_m[-1], run.y_m[-1], run.heading_rad[-1], V, omega,
                   period - run.t_s[-1])
    assert end[:2] == pytest.approx((0.0, 0.0), abs=1e-12)


def test_the_law_sees_exact_range_and_range_rate():
    seen = []
    run = integrate_unicycle(lambda m: seen.append(m) or 0.3, (1.0, 0.5, 2.0), 0.6,
                             [0.0, 0.1, 0.3], 0.5)
    assert [m.t_s for m in seen] == [0.0, 0.1, 0.3] and math.isnan(seen[0].period_s)
    assert seen[2].period_s == pytest.approx(0.2)
    for m in seen:
        assert m.range_m == pytest.approx(math.hypot(m.x_m, m.y_m))
        los = math.atan2(-m.y_m, -m.x_m)
        assert m.range_rate_mps == pytest.approx(-0.6 * math.cos(m.heading_rad - los))
    assert run.turn_rate_radps.tolist() == [0.3, 0.3, 0.3]


@pytest.mark.parametrize("ticks, end, law, key", [
    ([0.0, 0.0], 1.0, lambda m: 0.0, "ticks_s"),
    ([], 1.0, lambda m: 0.0, "ticks_s"),
    ([0.0, 0.5], 0.2, lambda m: 0.0, "end_s"),
    ([0.0, 0.5], 1.0, lambda m: math.nan, "turn_rate_radps"),
])
def test_bad_integrator_input_names_the_field(ticks, end, law, key):
    with pytest.raises(ParameterError) as caught:
        integrate_unicycle(law, (0.0, 0.0, 0.0), 0.5, ticks, end, (1.0, 1.0))
    assert caught.value.key == key


def test_set_ideal_on_a_scenario_file_replaces_its_sensing_keys_and_says_so(tmp_path, capsys):
    """``--set ideal=true`` works on the paper's scenario, whose file sets a 50 Hz loop: the
    file's key is replaced by the ideal value, named on stderr and in summary.json; the same key
    given on the command line beside ideal = true is still a contradiction."""
    paper = SCENARIOS / "paper_multi_entry.toml"
    s = load_scenario(paper, ["ideal=true"])
    assert s.ideal and s.controller.rate_hz == 200.0
    assert s.ideal_replaced == (("controller.rate_hz", 50.0, 200.0),)
    out = tmp_path / "run"
    code = main(["run", str(paper), "--set", "ideal=true", "--set", "duration_s=1", "--out",
                 str(out), "--no-record", "--no-expect"])
    assert code == 0
    assert "ideal = true replaces the scenario file's controller.rate_hz = 50.0 -> 200.0" in \
        capsys.readouterr().err
    import json
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ideal_replaced"] == {"controller.rate_hz": {"file": 50.0, "ran": 200.0}}
    with pytest.raises(ScenarioError) as caught:
        load_scenario(paper, ["ideal=true", "controller.rate_hz=50"])
    assert caught.value.key == "controller.rate_hz"
