"""The closed loop: determinism, the watchdog, failure handling, agreement with the ideal theory."""

from __future__ import annotations

import math
import os
import signal

import numpy as np
import pytest

from twin.control.reference import simulate_reference
from twin.scenario import load_scenario
from twin.scenario.overrides import UNSET
from twin.scenario.streams import tick_times_ns
from twin.sim.loop import run_scenario
from twin.trace.columns import COLUMN_NAMES

from .conftest import ENGINES, PAPER_MULTI, PAPER_SINGLE, nan_in_physics_after

IDEAL = {"ideal": True, "controller.rate_hz": UNSET}
"""Ideal sensing and actuation (twin.scenario.ideal: 1 ms physics, MoCap frames at the 200 Hz
ticks without latency or noise, frame-stamp range rate, no command latency, exact wheel speeds
without clamp or acceleration limit). paper_multi_entry.toml gives controller.rate_hz = 50,
which ideal = true refuses (it sets 200 Hz): the file's key is unset."""


def _traces_equal(a, b) -> None:
    for name in COLUMN_NAMES:
        np.testing.assert_array_equal(a.trace.view()[name], b.trace.view()[name], err_msg=name)


def test_same_seed_same_numbers_different_seed_different():
    noisy = {"duration_s": 8.0, "mocap.dropout_rate": 0.05, "mocap.position_noise_m": 0.001}
    a = run_scenario(load_scenario(PAPER_MULTI, noisy))
    b = run_scenario(load_scenario(PAPER_MULTI, noisy))
    _traces_equal(a, b)
    assert [e.t_ns for e in a.trace.events] == [e.t_ns for e in b.trace.events]
    strip = lambda s: {k: v for k, v in s.items() if k != "timing"}  # noqa: E731
    assert strip(a.summary) == strip(b.summary)
    c = run_scenario(load_scenario(PAPER_MULTI, {**noisy, "seed": 2}))
    assert not np.array_equal(a.trace.view()["x_m"], c.trace.view()["x_m"])


def test_tick_times_are_jittered_ordered_and_start_at_zero():
    ticks = tick_times_ns(10 * 10**9, 20_000_000, 2_000_000, np.random.default_rng(0))
    periods = np.diff(ticks)
    assert ticks[0] == 0 and ticks.size == 500
    assert periods.min() >= 16_000_000 and periods.max() <= 24_000_000
    assert periods.std() > 1_000_000


def test_mocap_blackout_stops_the_wheels_then_resumes():
    s = load_scenario(PAPER_MULTI, {"duration_s": 6.0, "mocap.blackouts_s": [[3.0, 3.5]]})
    result = run_scenario(s)
    c = result.trace.view()
    stops = [e for e in result.trace.events if e.kind == "watchdog_stop"]
    assert len(stops) == 1 and result.summary["watchdog_stops"] == 1
    # The last good frame (captured just before 3.0 s) arrives at 3.0 + latency; the watchdog may
    # only fire at the next tick after stale_after_s has passed.
    deadline = 3.0 + s.mocap.latency_s + s.controller.stale_after_s
    deadline += 1 / s.controller.rate_hz + s.controller.jitter_s
    assert deadline - 0.03 < stops[0].t_s <= deadline
    # The zero command reaches the wheels link.latency_s later; then the motors decelerate.
    t, speed = c["t_s"], np.maximum(np.abs(c["wheel_left_mps"]), np.abs(c["wheel_right_mps"]))
    applied = stops[0].t_s + s.link.latency_s
    assert np.all(c["wheel_left_cmd_mps"][(t >= stops[0].t_s) & (t < 3.5)] == 0.0)
    assert speed[(t > applied + 0.35) & (t < 3.5)].max() < 0.01
    assert any(e.kind == "watchdog_resume" for e in result.trace.events)
    assert speed[t > 5.0].min() > 0.5


def test_start_from_rest_starts_at_rest():
    result = run_scenario(
        load_scenario(PAPER_MULTI, {"duration_s": 2.0, "robot.start_from_rest": True})
    )
    c = result.trace.view()
    assert abs(c["wheel_left_mps"][0]) < 1e-6
    assert c["wheel_left_mps"][-1] > 0.5


class _RecordingSink:
    def __init__(self):
        self.opened = self.closed = False
        self.rows = 0
        self.summary = None

    def open(self, info):
        self.opened = True

    def write(self, block):
        self.rows += block.stop - block.start

    def close(self, summary):
        self.closed, self.summary = True, summary


@pytest.mark.parametrize("engine", ENGINES)
def test_divergence_ends_the_run_with_status_error_and_the_trace_so_far(monkeypatch, engine):
    sink = _RecordingSink()
    with nan_in_physics_after(monkeypatch, 2.0):
        result = run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 10.0}), [sink], engine)
    assert result.summary["status"] == "error"
    assert "diverged" in result.summary["error"] and "mjWARN_BADQ" in result.summary["error"]
    assert sink.closed and sink.summary["status"] == "error"
    assert 90 < result.trace.n < 110 and sink.rows == result.trace.n
    assert result.trace.events[-1].kind == "error"


@pytest.mark.parametrize("path", [PAPER_MULTI, PAPER_SINGLE])
def test_paper_scenarios_meet_their_expectations(path):
    summary = run_scenario(load_scenario(path)).summary
    failed = [e for e in summary["expectations"] if not e["pass"]]
    assert len(summary["expectations"]) >= 5  # the scenario's [expect] gates were all judged
    assert summary["status"] == "ok" and not failed
    assert summary["min_range_m"] > 0.4
    assert summary["final_turn_rate_radps"] == pytest.approx(-0.6, abs=0.02)
    assert max(summary["max_wheel_speed_mps"], summary["max_wheel_cmd_mps"]) <= 0.8137


IDEAL_CASES = {
    "paper_multi": {},
    "paper_single": {"controller.kappa": 0.05},
    "ccw": {"controller.direction": "ccw", "robot.bearing_deg": -38.0},
    "far_start": {"robot.range_m": 1.6, "robot.angle_deg": 120.0, "robot.bearing_deg": 60.0},
    "other_radii": {
        "circles.desired_m": 1.2,
        "circles.auxiliary_m": 0.9,
        "circles.safety_m": 0.5,
        "controller.delta": 0.4,
        "robot.range_m": 1.3,
        "robot.bearing_deg": 50.0,
    },
}


@pytest.mark.parametrize("case", list(IDEAL_CASES))
def test_ideal_twin_agrees_with_the_reference_model(case):
    s = load_scenario(PAPER_MULTI, {**IDEAL, "duration_s": 40.0, **IDEAL_CASES[case]})
    result = run_scenario(s)
    ref = simulate_reference(
        "blf",
        s.circles,
        s.robot.speed_mps,
        s.initial_range_m,
        s.initial_bearing_rad,
        40.0,
        delta=s.controller.delta,
        kappa=s.controller.kappa,
        direction=s.controller.direction,
    )
    c = result.trace.view()
    assert result.summary["aux_entries"] == ref.aux_entries
    assert result.summary["min_range_m"] == pytest.approx(ref.min_range_m, abs=0.01)
    first = c["t_s"] <= 20.0
    r_ref = np.interp(c["t_s"][first], ref.t_s, ref.r_m)
    rms = math.sqrt(float(np.mean((c["range_m"][first] - r_ref) ** 2)))
    assert rms < 0.01, f"range RMS {rms:.4f} m over the first 20 s"


def test_ctrl_c_closes_the_sinks_and_carries_the_result(monkeypatch):
    from twin.controller import controller as controller_module
    from twin.sim.loop import RunInterrupted

    real_tick = controller_module.CircumnavigationController.tick

    def tick(self, now_ns, frame):
        if now_ns > 1_000_000_000:
            raise KeyboardInterrupt
        return real_tick(self, now_ns, frame)

    monkeypatch.setattr(controller_module.CircumnavigationController, "tick", tick)
    sink = _RecordingSink()
    with pytest.raises(RunInterrupted) as info:
        run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 5.0}), [sink], engine="python")
    summary = info.value.result.summary
    assert sink.closed and summary["status"] == "error" and "interrupted" in summary["error"]
    assert 45 < info.value.result.trace.n <= 51


class _SigintSink(_RecordingSink):
    """Sends a real SIGINT to this process from inside its second block write, the spot where
    an immediate KeyboardInterrupt would abort the flush half-way."""

    def __init__(self):
        super().__init__()
        self.blocks = []

    def write(self, block):
        self.blocks.append((block.start, block.stop, [e.kind for e in block.events]))
        if len(self.blocks) == 2:
            os.kill(os.getpid(), signal.SIGINT)
        super().write(block)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_real_sigint_mid_flush_ends_the_run_on_whole_blocks(engine):
    from twin.sim.loop import RunInterrupted

    sink = _SigintSink()
    with pytest.raises(RunInterrupted) as info:
        run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 60.0}), [sink], engine)
    trace = info.value.result.trace
    stops = [start for start, _, _ in sink.blocks[1:]]
    assert stops == [stop for _, stop, _ in sink.blocks[:-1]], sink.blocks  # no block twice
    assert sink.blocks[-1][1] == trace.n == sink.rows and 100 < trace.n < 3000
    assert sink.blocks[-1][2][-1] == "error" and sink.closed
    assert info.value.result.summary["error"] == "interrupted (Ctrl-C)"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


class _BrokenSink(_RecordingSink):
    def close(self, summary):
        raise OSError("disk full")


def test_a_sink_that_fails_to_close_does_not_stop_the_others():
    broken, good = _BrokenSink(), _RecordingSink()
    result = run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 1.0}), [broken, good])
    assert good.closed and result.summary["status"] == "ok"
    assert "disk full" in result.summary["sink_errors"][0]


def test_without_the_extension_auto_runs_the_python_loop(monkeypatch):
    from twin.errors import ScenarioError
    from twin.sim.compiled import glue as compiled_loop

    monkeypatch.setattr(compiled_loop, "Loop", None)
    scenario = load_scenario(PAPER_MULTI, {"duration_s": 1.0})
    assert run_scenario(scenario).summary["timing"]["engine"] == "python"
    with pytest.raises(ScenarioError, match="was not built"):
        run_scenario(scenario, engine="compiled")


def test_the_python_loop_steps_the_physics_through_khepera_physics_step(monkeypatch):
    from twin.robot.physics import KheperaPhysics

    real_step, taken = KheperaPhysics.step, []

    def step(self, nstep=1):
        taken.append(nstep)
        real_step(self, nstep)

    monkeypatch.setattr(KheperaPhysics, "step", step)
    summary = run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 3.0}), engine="python").summary
    assert summary["status"] == "ok"
    assert sum(taken[1:]) == summary["timing"]["physics_steps"] > 1000  # [0]: settling at build


def test_the_controller_runs_the_blf_law_through_the_law_interface(monkeypatch):
    from twin.law.builtin import BLFLaw

    real_call, seen = BLFLaw.__call__, []

    def call(self, m):
        seen.append(m)
        return real_call(self, m)

    monkeypatch.setattr(BLFLaw, "__call__", call)
    result = run_scenario(load_scenario(PAPER_MULTI, {"duration_s": 3.0}), engine="python")
    measured = result.trace.view()["range_meas_m"]
    # MoCap at 100 Hz without losses: every 50 Hz tick after the first frame has a new one
    assert len(seen) == int(np.isfinite(measured).sum()) > 100
    assert all(math.isnan(m.bearing_rad) for m in seen)  # the range-only form
