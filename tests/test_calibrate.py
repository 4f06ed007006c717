"""``twin calibrate`` / ``twin replay`` end to end: a twin with hidden parameters stands in for
the robot, ``twin lab`` records a run against it, the fit recovers the hidden values."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import tomllib

from twin.clock import VirtualClock
from twin.paths import DEFAULT_SCENARIO
from twin.recording.run_folder import prepare_run_dir
from twin.scenario import load_scenario
from twin.standin.dryrun import DryRunOptions, lab_in_process

TWIN = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())"]
HIDDEN = {
    "robot_model.wheel_radius_m": 0.0206,
    "robot_model.axle_track_m": 0.107,
    "link.latency_s": 0.035,
    "robot_model.motor_time_constant_s": 0.03,  # the MJCF's 2.2 ms is too fast to see at 50 Hz
}
FIT = ("link.latency_s,mocap.latency_s,robot_model.wheel_radius_m,robot_model.axle_track_m,"
       "robot_model.motor_time_constant_s")
"""Not tyre_friction: in the model it acts through the contacts' creep in turns, correlated
with the axle track (-0.78) and the motor constant (+0.65) in a run at load 4, where the fit
used it (2.31 +- 0.08) to absorb jitter; in quiet runs it is flat (docs/sim-to-real.md)."""
LAB_S = 10
"""Seconds of lab run: in virtual time the stand-in has no real-time jitter, and 10 s identify
the keys as 20 s did (the fit took half as long: 11 s against 20 s at load 2.5)."""


def twin(*args: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*TWIN, *args], capture_output=True, text=True, timeout=timeout_s)


def record_lab_run(root):
    """A default-scenario lab run against the stand-in (``twin serve``) with the hidden values,
    both in virtual time: deterministic, and the stand-in applies every command exactly as its
    model says (no real-time jitter for the fit to absorb)."""
    served = load_scenario(DEFAULT_SCENARIO, [f"duration_s={LAB_S + 1}",
                                              *(f"{k}={v}" for k, v in HIDDEN.items())])
    lab = load_scenario(DEFAULT_SCENARIO, [f"duration_s={LAB_S}"])
    folder = root / "lab"
    prepare_run_dir(lab, folder)
    summary = lab_in_process(served, lab, DryRunOptions(str(DEFAULT_SCENARIO), (), record=False),
                             folder, VirtualClock())
    assert summary["status"] == "ok", summary["error"]
    return folder


def calibrate_run(lab_run, params=FIT, name="FIT.toml"):
    out = lab_run.parent / name
    done = twin("calibrate", str(lab_run), "--params", params, "--out", str(out), timeout_s=900)
    assert done.returncode == 0, done.stderr
    return out, json.loads(out.with_suffix(".json").read_text()), done.stderr


REQUIRED = ("link.latency_s", "robot_model.wheel_radius_m", "robot_model.axle_track_m",
            "robot_model.motor_time_constant_s")


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A lab run (in virtual time, so never retaken) and its fit."""
    lab = record_lab_run(tmp_path_factory.mktemp("calibrate"))
    out, report, _ = calibrate_run(lab)
    return lab, out, report


@pytest.fixture(scope="module")
def lab_run(calibrated):
    return calibrated[0]


@pytest.fixture(scope="module")
def fit(calibrated):
    return calibrated[1], calibrated[2]


def test_the_lab_run_leaves_a_replay_log(lab_run):
    for name in ("ticks.csv", "wheels.csv", "frames.csv", "scenario.toml", "summary.json"):
        assert (lab_run / name).is_file(), name
    ticks = (lab_run / "ticks.csv").read_text().splitlines()
    assert len(ticks) >= 50 * LAB_S * 0.9
    assert len((lab_run / "frames.csv").read_text().splitlines()) >= 100 * LAB_S * 0.9


def stand_in_latency_s(lab_run) -> float:
    """The stand-in robot's true command latency: the lab's D reaches ``twin serve`` after the
    loopback transport (half the median E round trip), then waits ``link.latency_s`` (and for
    the next physics step, which the replay models as the offline twin has it)."""
    rows = [line.split(",") for line in (lab_run / "wheels.csv").read_text().splitlines()[1:]]
    rtt = sorted(float(r[1]) - float(r[0]) for r in rows)
    return HIDDEN["link.latency_s"] + 0.5 * rtt[len(rtt) // 2]


def test_calibrate_recovers_the_hidden_values(lab_run, fit):
    """Within each key's reported standard error (3 sigma) and the issue's tolerances: the
    latency to 10 % or its standard error (the dsPic's unknown latch phase makes the E
    readings' age uncertain by 2.9 ms, twin.robot.dspic), radius and track to 1 %, the motor
    constant to 20 % where it is reported identifiable."""
    out, report = fit
    params = report["params"]
    value = {k: p["value"] for k, p in params.items()}
    se = {k: p["std_error"] for k, p in params.items()}
    truth = stand_in_latency_s(lab_run)
    assert 0.035 <= truth < 0.04
    assert value["link.latency_s"] == pytest.approx(truth, rel=0.10)
    assert value["robot_model.wheel_radius_m"] == pytest.approx(0.0206, rel=0.01)
    assert value["robot_model.axle_track_m"] == pytest.approx(0.107, rel=0.01)
    if params["robot_model.motor_time_constant_s"]["identifiable"]:
        assert value["robot_model.motor_time_constant_s"] == pytest.approx(0.03, rel=0.20)
    for key in ("robot_model.wheel_radius_m", "robot_model.axle_track_m"):
        assert params[key]["identifiable"], key
        assert 0 < se[key] < 0.01 * abs(value[key]), key
        assert abs(value[key] - HIDDEN[key]) < 3 * se[key], key
    fitted = tomllib.loads(out.read_text())  # the identifiable keys, and only those
    for key, p in params.items():
        section, name = key.split(".")
        assert (name in fitted.get(section, {})) == p["identifiable"], key
    before, after = report["residual_rms_before"], report["residual_rms_after"]
    assert after["position_m"] < 0.2 * before["position_m"]
    held = report["validation"]["runs"][0]  # one run: its last 30 % held out
    assert held["run"].endswith("[0.7, 1]") and held["segments"] >= 2
    assert held["after"]["position_m"] < 0.2 * held["before"]["position_m"]
    assert set(report["profiles"]) == {"link.latency_s", "mocap.latency_s"}


def test_replay_errors_shrink_after_calibration(lab_run, fit):
    out, _ = fit
    reports = {}
    for name, extra in (("before", ()), ("after", ("--overrides", str(out)))):
        folder = lab_run.parent / f"replay-{name}"
        done = twin("replay", str(lab_run), "--out", str(folder), *extra, timeout_s=300)
        assert done.returncode == 0, done.stderr
        assert "prediction errors" in done.stdout
        assert (folder / "replay.png").stat().st_size > 10_000
        report = json.loads((folder / "replay.json").read_text())
        reports[name] = report["horizons"]
        # 5 s segments may all hold a stall on a loaded machine: skipped, and said so
        assert set(report["horizons"]) | set(report["skipped_horizons"]) == {"1", "2", "5"}
    assert {"1", "2"} <= set(reports["before"])
    for h in ("1", "2"):
        before, after = reports["before"][h], reports["after"][h]
        assert before["segments"] >= 3
        assert after["position_rms_m"] < 0.5 * before["position_rms_m"], h
        assert after["heading_rms_rad"] < 0.5 * before["heading_rms_rad"], h
        assert after["wheel_rms_mps"] < before["wheel_rms_mps"], h
    again = twin("replay", str(lab_run), "--out", str(lab_run.parent / "replay-after"))
    assert again.returncode == 2 and "--overwrite" in again.stderr  # never overwrites silently


def test_a_fit_that_cannot_explain_the_wheels_says_so(lab_run):
    """The MoCap latency alone cannot explain the encoder readings of a robot whose link and
    motor are slower than the twin's defaults: the residual stays, and calibrate warns."""
    out, report, stderr = calibrate_run(lab_run, "mocap.latency_s", "MOCAP_ONLY.toml")
    assert report["residual_rms_after"]["wheel_mps"] > 0.001
    assert "wheel-speed residual" in report["misfit"]
    assert "twin: warning:" in stderr and "wheel-speed residual" in stderr
    assert "# WARNING:" in out.read_text()
