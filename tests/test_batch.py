"""The batched many-worlds path: every run equal to the one-at-a-time loop, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from khepera_twin import physics as physics_module
from khepera_twin.batch import batchable, group_by_timestep, run_batch
from khepera_twin.batch_law import (
    ArrayBLFParams,
    LawTable,
    atan2,
    hypot,
    law_key,
    wheel_units,
)
from khepera_twin.batch_plan import plan_world
from khepera_twin.batch_schedule import MAX_BLOCK_STEPS, build_schedule
from khepera_twin.batch_sweep import (
    MIN_RUNS,
    MIN_RUNS_COMPILED,
    BatchedExecutor,
    prefer_batched,
)
from khepera_twin.control.laws import BLFParams, blf_turn_rate_range_only
from khepera_twin.drive import unicycle_to_wheels
from khepera_twin.loop import run_scenario
from khepera_twin.paths import DEFAULT_SCENARIO
from khepera_twin.scenario import load_scenario
from khepera_twin.sweep.execute import SerialExecutor, execute_run
from khepera_twin.sweep.spec import expand, load_sweep
from khepera_twin.trace import COLUMN_NAMES

from .conftest import PAPER_MULTI

DURATION_S = 4.0
CASES: dict[str, dict[str, object]] = {
    "paper": {"seed": 3},
    "lab_noise": {
        "seed": 4,
        "mocap.position_noise_m": 0.002,
        "mocap.yaw_noise_deg": 0.5,
        "mocap.dropout_rate": 0.05,
        "controller.jitter_s": 0.004,
        "mocap.latency_s": 0.012,
        "link.latency_s": 0.025,
    },
    "no_latency_high_kappa": {
        "seed": 5,
        "mocap.latency_s": 0.0,
        "link.latency_s": 0.0,
        "controller.jitter_s": 0.0,
        "controller.kappa": 0.05,
    },
    "rest_start_blackouts": {
        "seed": 6,
        "robot.start_from_rest": True,
        "mocap.blackouts_s": [[1.0, 1.5], [2.5, 2.55]],
    },
    "shorter_run": {"seed": 14, "duration_s": 2.5, "mocap.latency_s": 0.03},
    "ccw": {"seed": 7, "controller.direction": "ccw", "robot.bearing_deg": -38.0},
    "cao_head_on": {
        "seed": 8,
        "controller.law": "cao",
        "robot.range_m": 0.72,
        "robot.angle_deg": 20.0,
        "robot.bearing_deg": 0.0,
    },
    "true_bearing": {"seed": 9, "controller.bearing_source": "true", "mocap.yaw_noise_deg": 2.0},
    "frame_clock_odd_rates": {
        "seed": 10,
        "controller.range_rate_clock": "frame",
        "mocap.rate_hz": 125.0,
        "controller.rate_hz": 31.25,
        "link.latency_s": 0.031,
    },
    "fast_saturating": {"seed": 11, "robot.speed_mps": 0.8, "controller.kappa": 0.2},
    "fine_step_bursts": {
        "seed": 12,
        "physics.timestep_s": 0.001,
        "mocap.dropout_rate": 0.1,
        "mocap.dropout_burst_s": 0.2,
    },
    "fine_step_cao_true_ccw": {
        "seed": 13,
        "physics.timestep_s": 0.001,
        "controller.law": "cao",
        "controller.bearing_source": "true",
        "controller.direction": "ccw",
        "robot.bearing_deg": -60.0,
    },
    # 20 ms steps under a jittery 50 Hz loop: two ticks' commands can fall due at one step
    "coarse_step_a": {
        "seed": 15,
        "physics.timestep_s": 0.02,
        "mocap.rate_hz": 50.0,
        "controller.jitter_s": 0.009,
        "link.latency_s": 0.0,
    },
    "coarse_step_b": {
        "seed": 16,
        "physics.timestep_s": 0.02,
        "mocap.rate_hz": 50.0,
        "controller.jitter_s": 0.009,
        "link.latency_s": 0.0,
        "mocap.latency_s": 0.0,
    },
}


def _scenario(overrides: dict[str, object], duration_s: float = DURATION_S):
    return load_scenario(PAPER_MULTI, {"duration_s": duration_s, **overrides})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    scenarios = [_scenario(o) for o in CASES.values()]
    batched = run_batch(scenarios, nthread=2)
    single = [run_scenario(s) for s in scenarios]
    return dict(zip(CASES, zip(single, batched, strict=True), strict=True))


def _assert_same_run(single, batched) -> None:
    assert batched.trace.n == single.trace.n
    for name in COLUMN_NAMES:
        np.testing.assert_array_equal(batched.trace.view()[name], single.trace.view()[name], name)
    assert batched.trace.events == single.trace.events
    strip = lambda s: {k: v for k, v in s.items() if k != "timing"}  # noqa: E731
    assert strip(batched.summary) == strip(single.summary)


@pytest.mark.parametrize("case", CASES)
def test_batched_run_equals_the_one_at_a_time_run(runs, case):
    single, batched = runs[case]
    assert "batch_size" in batched.summary["timing"], "the world did not run in a batch"
    _assert_same_run(single, batched)


def test_the_cases_exercise_every_event_and_both_time_step_groups(runs):
    kinds = {e.kind for single, _ in runs.values() for e in single.trace.events}
    assert kinds >= {
        "aux_entry",
        "aux_exit",
        "safety_breach",
        "saturation",
        "barrier_breach",
        "stale_mocap",
        "watchdog_stop",
        "watchdog_resume",
    }
    sizes = {batched.summary["timing"]["batch_size"] for _, batched in runs.values()}
    assert sizes == {len(CASES) - 4, 2}
    coarse = [plan_world(_scenario(CASES[c])) for c in ("coarse_step_a", "coarse_step_b")]
    assert not all(plan.last_at_due.all() for plan in coarse)  # a command overtaken at its step


def test_a_diverging_world_leaves_the_batch_and_the_others_go_on(monkeypatch, tmp_path):
    """A roll rate of 3000 rad/s at the start makes MuJoCo warn (BADQACC) after ~0.2 s."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT here
    real_reset = physics_module.KheperaPhysics.reset

    def reset(self, x_m, y_m, heading_rad, speed_mps=0.0):
        real_reset(self, x_m, y_m, heading_rad, speed_mps)
        if x_m > 50.0:  # the world whose target stands at x = 100 m
            self.data.qvel[4] = 3000.0

    monkeypatch.setattr(physics_module.KheperaPhysics, "reset", reset)
    far = {"target.x_m": 100.0, "robot.x_m": 101.0, "robot.y_m": 0.8, "lab.arena_radius_m": 2.0}
    scenarios = [_scenario({"seed": 1}), _scenario({"seed": 2, **far}), _scenario({"seed": 3})]
    batched = run_batch(scenarios, nthread=2)
    single = [run_scenario(s) for s in scenarios]
    failed = single[1].summary
    assert failed["status"] == "error" and "mjWARN_BADQACC" in failed["error"]
    assert 0 < single[1].trace.n < 20
    for one, many in zip(single, batched, strict=True):
        _assert_same_run(one, many)
    assert [("batch_size" in r.summary["timing"]) for r in batched] == [True, False, True]


def test_a_lane_per_thread_gives_the_same_runs():
    """16 worlds on 2 threads run as 2 one-thread batches of 8 (``batch._run_lanes``)."""
    from khepera_twin.batch import MIN_LANE_WORLDS

    noisy = {"mocap.dropout_rate": 0.05, "controller.jitter_s": 0.004, "link.latency_s": 0.02}
    scenarios = [
        _scenario({**noisy, "seed": 100 + i, "controller.law": ("blf", "cao")[i % 2]}, 3.0)
        for i in range(2 * MIN_LANE_WORLDS)
    ]
    batched = run_batch(scenarios, nthread=2)
    assert [r.summary["timing"].get("batch_size") for r in batched] == [MIN_LANE_WORLDS] * 16
    for one, many in zip(map(run_scenario, scenarios), batched, strict=True):
        _assert_same_run(one, many)


def test_blocks_never_pass_a_command_that_needs_an_uncaptured_frame():
    scenarios = [_scenario(o, 2.0) for o in CASES.values() if "physics.timestep_s" not in o]
    plans = [plan_world(s) for s in scenarios]
    schedule = build_schedule(plans, np.zeros(len(plans), dtype=np.int64))
    bounds = np.asarray(schedule.bounds)
    assert np.all(np.diff(bounds) > 0)
    for plan in plans:
        due = plan.due_step[plan.due_step < bounds[-1]]
        block_start = bounds[np.searchsorted(bounds, due, "right") - 1]
        assert np.all(plan.ready_step[: due.size] <= block_start)
        assert plan.final_step in schedule.bounds


def test_a_long_common_blackout_is_stepped_in_capped_blocks():
    blackout = {"mocap.blackouts_s": [[0.5, 2.5]], "controller.stale_after_s": 0.2}
    scenarios = [_scenario({"seed": s, **blackout}, 3.0) for s in (1, 2)]
    schedule = build_schedule([plan_world(s) for s in scenarios], np.zeros(2, dtype=np.int64))
    assert max(np.diff(schedule.bounds)) == MAX_BLOCK_STEPS
    for one, many in zip(map(run_scenario, scenarios), run_batch(scenarios), strict=True):
        _assert_same_run(one, many)


def test_laws_with_per_tick_parameter_arrays_equal_the_scalar_path():
    rng = np.random.default_rng(5)
    scenarios = [
        _scenario({"controller.kappa": k, "controller.delta": d, "robot.speed_mps": v})
        for k, d, v in zip(
            rng.uniform(0.01, 0.3, 6),
            rng.uniform(0.3, 0.9, 6),
            rng.uniform(0.2, 0.8, 6),
            strict=True,
        )
    ]
    world = rng.integers(0, len(scenarios), 400)
    table = LawTable(scenarios, world)
    r = rng.uniform(0.5, 2.5, world.size)
    rdot = rng.uniform(-1.0, 1.0, world.size)
    params = table.blf_params(slice(None), "cw")
    assert isinstance(params, ArrayBLFParams)
    many = blf_turn_rate_range_only(r, rdot, params)
    for i, w in enumerate(world.tolist()):
        s, c = scenarios[w], scenarios[w].controller
        one = blf_turn_rate_range_only(
            float(r[i]), float(rdot[i]), BLFParams(s.circles, s.robot.speed_mps, c.delta, c.kappa)
        )
        for got, want in zip(many, one, strict=True):
            assert got[i] == want or (math.isnan(got[i]) and math.isnan(want))


def test_element_wise_helpers_equal_the_scalar_functions():
    rng = np.random.default_rng(6)
    x, y = rng.uniform(-3, 3, 5000), rng.uniform(-3, 3, 5000)
    assert hypot(x, y).tolist() == [math.hypot(a, b) for a, b in zip(x, y, strict=True)]
    assert atan2(y, x).tolist() == [math.atan2(b, a) for a, b in zip(x, y, strict=True)]
    speed = rng.uniform(0.1, 0.8, 5000)
    omega = np.concatenate((rng.uniform(-40, 40, 4000), np.zeros(1000)))
    units, saturated = wheel_units(speed, omega)
    for i in range(speed.size):
        want = unicycle_to_wheels(float(speed[i]), float(omega[i]))
        assert (units[i, 0], units[i, 1], saturated[i]) == want[0:2] + want[4:5]
    assert saturated.any() and not saturated.all()


def test_worlds_group_by_time_step():
    coarse, fine = _scenario({}), _scenario({"physics.timestep_s": 0.001})
    assert group_by_timestep([coarse, fine, coarse]) == {2_000_000: [0, 2], 1_000_000: [1]}
    assert batchable([coarse, fine, coarse]) and not batchable([coarse, fine])
    assert law_key(coarse) != law_key(_scenario({"controller.direction": "ccw"}))


def test_batched_sweep_rows_equal_execute_run_rows(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        f'base = "{PAPER_MULTI}"\nruns = 7\nseed = 11\n[set]\nduration_s = 2.0\n'
        '[random]\n"robot.range_m" = [0.3, 1.6]\n"controller.kappa" = [0.01, 0.2]\n'
    )
    runs = expand(load_sweep(sweep))
    serial = list(SerialExecutor().map_unordered(runs, execute_run))
    batched = list(BatchedExecutor(nthread=2, chunk=4).map_unordered(runs, execute_run))
    assert [r["status"] for r in batched].count("failed") >= 1  # starts inside r_s fail to load
    assert [r["status"] for r in batched].count("ok") >= 3
    assert sorted(map(repr, batched)) == sorted(map(repr, serial))


def test_the_sweep_picks_the_batched_path_only_without_recording():
    assert prefer_batched(64, record=False)
    assert not prefer_batched(64, record=True)
    assert not prefer_batched(64, record=False, scheduler="tcp://127.0.0.1:8786")
    assert not prefer_batched(2, record=False)
    assert BatchedExecutor(nthread=3).workers == 3 and BatchedExecutor().workers >= 1
    assert prefer_batched(MIN_RUNS, record=False) and not prefer_batched(MIN_RUNS - 1, False)
    assert not prefer_batched(MIN_RUNS_COMPILED - 1, record=False, compiled=True)
    assert prefer_batched(MIN_RUNS_COMPILED, record=False, compiled=True)


def test_auto_sweeps_the_compiled_law_in_processes_and_the_baseline_in_a_batch():
    import argparse

    from khepera_twin import compiled_loop
    from khepera_twin.cli.sweep import choose_executor

    args = argparse.Namespace(executor="auto", record=False, scheduler=None, workers=None)
    blf = [load_scenario(DEFAULT_SCENARIO, {"seed": i}) for i in range(MIN_RUNS)]
    many = [load_scenario(DEFAULT_SCENARIO, {"seed": i}) for i in range(MIN_RUNS_COMPILED)]
    assert isinstance(choose_executor(args, many), BatchedExecutor)
    cao = [load_scenario(DEFAULT_SCENARIO, {"seed": i, "controller.law": "cao"})
           for i in range(MIN_RUNS)]
    assert isinstance(choose_executor(args, cao), BatchedExecutor)
    chosen = choose_executor(args, blf)
    assert isinstance(chosen, BatchedExecutor) != compiled_loop.available()
