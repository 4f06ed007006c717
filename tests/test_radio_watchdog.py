"""The radio-silence watchdog: with ``ranging.source = "radio"``, no reading for
``ranging.stale_after_s`` after the first stops the wheels, as a stale MoCap frame does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.controller.controller import CircumnavigationController
from twin.errors import ScenarioError
from twin.paths import DEFAULT_SCENARIO
from twin.robot.mocap import MocapFrame
from twin.robot.ranging import RadioRanging, RangeFeed
from twin.scenario import apply_overrides, read_toml, validate
from twin.units import NS_PER_S

PERIOD_NS = 20_000_000
SILENT_S = (2.0, 3.0)  # the radio's replies in this window are lost


def radio_scenario(**ranging):
    raw = read_toml(DEFAULT_SCENARIO)
    items = {"ranging.source": "radio", "ranging.rate_hz": 50.0, "ranging.latency_s": 0.005,
             "ranging.noise_std_m": 0.0, "duration_s": 5.0,
             **{f"ranging.{k}": v for k, v in ranging.items()}}
    return validate(apply_overrides(raw, items))


def run_ticks(scenario):
    """Tick the controller at 50 Hz for 5 s with a fresh valid frame each tick (the robot held
    on the desired circle), the radio emulated on the frames' range (as in the lab) and silent
    in SILENT_S; -> tick times [s], watchdog flags."""
    controller = CircumnavigationController(scenario)
    sensor = RadioRanging(scenario.ranging, scenario.duration_ns, np.random.SeedSequence(0))
    for n in range(sensor.count):
        if SILENT_S[0] <= n / scenario.ranging.rate_hz < SILENT_S[1]:
            sensor._lost_list[n] = True  # a silent radio (the test's stand-in for a dead link)
    controller.estimator.attach(RangeFeed(sensor, emulate=True))
    times, watchdog = [], []
    for k in range(round(scenario.duration_ns / PERIOD_NS)):
        now = k * PERIOD_NS
        angle = 0.6 * now / NS_PER_S
        frame_args = (k, now, now, math.cos(angle), math.sin(angle), angle + math.pi / 2, True)
        step = controller.tick(now, MocapFrame(*frame_args))
        times.append(now / NS_PER_S)
        watchdog.append(step.watchdog)
        if step.watchdog:
            assert step.command.left_units == step.command.right_units == 0
    return np.array(times), np.array(watchdog)


def test_silence_longer_than_stale_after_stops_the_wheels_and_readings_resume_them():
    times, watchdog = run_ticks(radio_scenario(stale_after_s=0.3))
    last_heard = SILENT_S[0] - 0.02 + 0.005  # the last reading before the silence arrives
    expected = (times - last_heard > 0.3) & (times < SILENT_S[1] + 0.005)
    assert watchdog.any()
    np.testing.assert_array_equal(watchdog, expected)


def test_silence_shorter_than_stale_after_is_held_through():
    _, watchdog = run_ticks(radio_scenario(stale_after_s=1.5))
    assert not watchdog.any()


def test_stale_after_must_exceed_the_reading_period():
    with pytest.raises(ScenarioError, match=r"ranging.stale_after_s.*reading period"):
        radio_scenario(rate_hz=10.0, stale_after_s=0.1)
    with pytest.raises(ScenarioError, match="ranging.stale_after_s.*applies only"):
        validate(apply_overrides(read_toml(DEFAULT_SCENARIO), {"ranging.stale_after_s": 1.0}))


def test_an_offline_run_with_a_lossy_radio_stops_in_its_silences():
    from twin.sim.loop import run_scenario

    lossy = {"ranging.source": "radio", "ranging.rate_hz": 20.0, "ranging.loss_probability": 0.6,
             "duration_s": 10.0}
    raw = read_toml(DEFAULT_SCENARIO)
    watched = run_scenario(validate(apply_overrides(raw, {**lossy, "ranging.stale_after_s": 0.3})))
    cols = watched.trace.view()
    assert watched.summary["watchdog_stops"] >= 1
    assert np.all(cols["turn_rate_cmd_radps"][cols["stale"]] == 0.0)
    assert np.all(cols["wheel_left_cmd_mps"][cols["stale"]] == 0.0)
    stops = [e for e in watched.trace.events if e.kind == "watchdog_stop"]
    assert len(stops) == watched.summary["watchdog_stops"]
    assert all("ranging.stale_after_s" in e.message for e in stops)  # names the radio's rule
    unwatched = run_scenario(validate(apply_overrides(raw, {**lossy,
                                                            "ranging.stale_after_s": 100.0})))
    assert unwatched.summary["watchdog_stops"] == 0


def test_the_default_is_one_second_or_five_reading_periods_for_a_slow_radio():
    assert radio_scenario().ranging.stale_after_s == 1.0
    assert radio_scenario(rate_hz=2.0).ranging.stale_after_s == 2.5
