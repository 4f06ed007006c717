"""KheperaPhysics: the simulated Khepera IV rolls, turns, accelerates and fails like the robot."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from twin.errors import ScenarioError, SimulationDivergedError
from twin.robot import hardware
from twin.robot.physics import KheperaPhysics, PhysicsInputError

DT_S = 0.002
STEPS_PER_BLOCK = 5
WEBOTS_WHEEL_ACCEL_RADPS2 = 130.45
"""Webots Khepera4.proto motor acceleration [rad/s^2]; the model's torque limit comes from it."""
RIM_ACCEL_MPS2 = WEBOTS_WHEEL_ACCEL_RADPS2 * hardware.WHEEL_RADIUS_M


@pytest.fixture
def physics() -> KheperaPhysics:
    return KheperaPhysics(timestep_s=DT_S)


def _run(physics: KheperaPhysics, duration_s: float) -> np.ndarray:
    """Step for duration_s [s] in step(5) blocks; rows (t_s, x_m, y_m, yaw_rad, v_left, v_right)."""
    rows = []
    end_s = physics.time_s + duration_s
    while physics.time_s < end_s - 1e-9:
        physics.step(STEPS_PER_BLOCK)
        rows.append((physics.time_s, *physics.pose(), *physics.wheel_speeds()))
    return np.array(rows)


def _fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Algebraic (Kasa) least-squares circle: x^2 + y^2 = 2 a x + 2 b y + c, R^2 = c + a^2 + b^2."""
    A = np.column_stack([2.0 * x, 2.0 * y, np.ones_like(x)])
    (a, b, c), *_ = np.linalg.lstsq(A, x**2 + y**2, rcond=None)
    return float(a), float(b), math.sqrt(c + a * a + b * b)


def test_model_constants_match_hardware(physics: KheperaPhysics) -> None:
    assert physics.true_wheel_radius_m == pytest.approx(hardware.WHEEL_RADIUS_M, abs=1e-12)
    assert physics.wheel_radius_m == hardware.WHEEL_RADIUS_M  # what set-points convert with
    assert physics.wheel_base_m == pytest.approx(hardware.WHEEL_BASE_M, abs=1e-12)
    assert physics.body_radius_m == pytest.approx(hardware.BODY_RADIUS_M, abs=1e-12)
    assert physics.max_wheel_speed_mps == pytest.approx(hardware.MAX_WHEEL_SPEED_MPS, abs=1e-6)


def test_circle_radius_matches_v_over_omega(physics: KheperaPhysics) -> None:
    """Wheel speeds V +- Omega d_w / 2 for V = 0.6 m/s, Omega = -0.6 rad/s trace a 1 m circle."""
    V, Omega = 0.6, -0.6
    half = 0.5 * Omega * physics.wheel_base_m
    physics.reset(0.0, 0.0, 0.0, speed_mps=V)
    physics.set_wheel_speeds(V - half, V + half)
    rows = _run(physics, 25.0)
    steady = rows[rows[:, 0] > 2.0]
    cx, cy, radius = _fit_circle(steady[:, 1], steady[:, 2])
    assert radius == pytest.approx(V / abs(Omega), abs=3e-3)
    assert (cx, cy) == pytest.approx((0.0, -1.0), abs=0.02)  # clockwise: centre to the right
    yaw_rate = np.diff(np.unwrap(steady[:, 3])) / np.diff(steady[:, 0])
    assert np.median(yaw_rate) == pytest.approx(Omega, rel=5e-3)


def test_straight_line_speed(physics: KheperaPhysics) -> None:
    physics.reset(0.2, -0.1, 0.7, speed_mps=0.6)
    physics.set_wheel_speeds(0.6, 0.6)
    x0, y0, _ = physics.pose()
    rows = _run(physics, 5.0)
    distance = math.hypot(rows[-1, 1] - x0, rows[-1, 2] - y0)
    assert distance / 5.0 == pytest.approx(0.6, rel=5e-3)
    assert rows[-1, 3] == pytest.approx(0.7, abs=1e-3)


def test_wheel_step_is_acceleration_limited(physics: KheperaPhysics) -> None:
    """From rest to 0.6 m/s: the rim speed ramps at the Webots limit 130.45 x 0.021 m/s^2."""
    physics.reset(0.0, 0.0, 0.0)
    physics.set_wheel_speeds(0.6, 0.6)
    t, v = [], []
    for _ in range(200):
        physics.step(1)
        t.append(physics.time_s)
        v.append(physics.wheel_speeds()[0])
    t, v = np.array(t), np.array(v)
    ramp = (v > 0.1) & (v < 0.5)
    slope = np.polyfit(t[ramp], v[ramp], 1)[0]
    assert slope == pytest.approx(RIM_ACCEL_MPS2, rel=0.02)
    assert t[np.argmax(v >= 0.57)] == pytest.approx(0.57 / RIM_ACCEL_MPS2, abs=0.01)
    assert v[-1] == pytest.approx(0.6, abs=1e-3)
    body_speed = physics.data.qvel[0]
    assert body_speed == pytest.approx(0.6, abs=3e-3)


def test_reset_at_speed_has_no_transient(physics: KheperaPhysics) -> None:
    physics.reset(1.0, 2.0, -2.0, speed_mps=0.6)
    assert physics.wheel_speeds() == pytest.approx((0.6, 0.6))
    physics.set_wheel_speeds(0.6, 0.6)
    speeds = []
    for _ in range(100):
        physics.step(1)
        speeds.append(math.hypot(*physics.data.qvel[:2]))
    assert np.allclose(speeds, 0.6, rtol=1e-3)
    assert physics.pose()[2] == pytest.approx(-2.0, abs=1e-6)


def test_reset_at_rest_stays_put(physics: KheperaPhysics) -> None:
    physics.reset(-0.5, 0.25, math.pi / 3)
    physics.step(250)
    assert physics.pose() == pytest.approx((-0.5, 0.25, math.pi / 3), abs=1e-7)
    assert physics.time_s == pytest.approx(0.5)


def test_commands_beyond_the_limit_are_clamped(physics: KheperaPhysics) -> None:
    physics.reset(0.0, 0.0, 0.0, speed_mps=0.8)
    physics.set_wheel_speeds(5.0, -5.0)
    physics.step(500)
    left, right = physics.wheel_speeds()
    assert left == pytest.approx(physics.max_wheel_speed_mps, rel=1e-3)
    assert right == pytest.approx(-physics.max_wheel_speed_mps, rel=1e-3)


@pytest.mark.parametrize("field", ["qvel", "qpos"])
def test_divergence_raises(
    physics: KheperaPhysics, field: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    physics.step(10)
    getattr(physics.data, field)[0] = np.nan
    with pytest.raises(SimulationDivergedError) as caught:
        physics.step(5)
    expected = "mjWARN_BADQVEL" if field == "qvel" else "mjWARN_BADQPOS"
    assert expected in caught.value.warnings
    assert caught.value.time_s == pytest.approx(10 * DT_S)
    physics.reset(0.0, 0.0, 0.0)
    physics.step(5)  # a reset clears the warning counters


def test_non_finite_state_is_named(
    physics: KheperaPhysics, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With MuJoCo's auto-reset off the NaN stays in the state; the error says so."""
    monkeypatch.chdir(tmp_path)
    physics.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    physics.data.qvel[-1] = np.inf
    with pytest.raises(SimulationDivergedError, match="not finite") as caught:
        physics.step(1)
    assert "mjWARN_BADQVEL" in caught.value.warnings


def test_markers_move_and_resize(physics: KheperaPhysics) -> None:
    m, d = physics.model, physics.data
    sites = ["target", "circle_desired", "circle_auxiliary", "circle_safety"]
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in sites]
    for target, radii in (((1.5, -0.5), (1.0, 0.8, 0.5)), ((-2.0, 3.0), (0.6, 0.45, 0.3))):
        physics.place_markers(target, *radii)
        for i in ids:
            assert d.site_xpos[i][:2] == pytest.approx(target)
        assert [m.site_size[i][0] for i in ids[1:]] == pytest.approx(radii)


def test_markers_make_no_contacts(physics: KheperaPhysics) -> None:
    physics.place_markers((0.0, 0.0), 1.0, 0.8, 0.5)
    physics.reset(0.0, 0.0, 0.0, speed_mps=0.3)
    physics.set_wheel_speeds(0.3, 0.3)
    physics.step(50)
    tyres_and_supports = 4
    assert physics.data.ncon == tyres_and_supports


def test_same_inputs_give_identical_trajectories() -> None:
    def trajectory() -> np.ndarray:
        physics = KheperaPhysics(timestep_s=DT_S)
        physics.reset(0.3, -0.4, 1.2, speed_mps=0.5)
        rng = np.random.default_rng(7)
        states = []
        for _ in range(300):
            physics.set_wheel_speeds(*rng.uniform(-0.8, 0.8, size=2))
            physics.step(STEPS_PER_BLOCK)
            states.append(np.concatenate([physics.data.qpos, physics.data.qvel]))
        return np.array(states)

    np.testing.assert_array_equal(trajectory(), trajectory())


@pytest.mark.parametrize("bad", [0.0, -0.002, math.nan, math.inf, "fast"])
def test_bad_timestep_rejected(bad: object) -> None:
    with pytest.raises(PhysicsInputError) as caught:
        KheperaPhysics(timestep_s=bad)  # type: ignore[arg-type]
    assert isinstance(caught.value, ScenarioError) and isinstance(caught.value, ValueError)
    assert caught.value.key == "physics.timestep_s"
    assert caught.value.value == bad or bad != bad  # NaN != NaN


def test_bad_commands_rejected(physics: KheperaPhysics) -> None:
    with pytest.raises(PhysicsInputError):
        physics.set_wheel_speeds(math.nan, 0.1)
    with pytest.raises(PhysicsInputError):
        physics.reset(0.0, math.inf, 0.0)
    with pytest.raises(PhysicsInputError, match="nstep"):
        physics.step(0)
    with pytest.raises(PhysicsInputError, match="circles.safety_m"):
        physics.place_markers((0.0, 0.0), 1.0, 0.8, 0.0)


def test_contact_time_constant_follows_the_timestep() -> None:
    def tyre_solref(physics: KheperaPhysics) -> float:
        tyre = mujoco.mj_name2id(physics.model, mujoco.mjtObj.mjOBJ_GEOM, "left_tyre")
        return float(physics.model.geom_solref[tyre][0])

    assert tyre_solref(KheperaPhysics(timestep_s=0.001)) == pytest.approx(0.004)
    assert tyre_solref(KheperaPhysics(timestep_s=0.002)) == pytest.approx(0.004)
    assert tyre_solref(KheperaPhysics(timestep_s=0.005)) == pytest.approx(0.010)


def test_long_timestep_still_rolls_true() -> None:
    physics = KheperaPhysics(timestep_s=0.005)
    physics.reset(0.0, 0.0, 0.0, speed_mps=0.6)
    physics.set_wheel_speeds(0.6, 0.6)
    physics.step(400)
    assert physics.pose()[0] / physics.time_s == pytest.approx(0.6, rel=5e-3)
