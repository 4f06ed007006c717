"""The offline ablations of the law's (r, rdot) (``[ablation]``) and ``controller.barrier_floor``.

Each ablation must substitute exactly what it says, tick by tick against the trace's own truth
(``range_m``, ``range_rate_true_mps``), with the law's output recomputed from the substituted
pair; the compiled loop must refuse an ablated scenario and mirror a non-default floor.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from twin.cli import main
from twin.control.blf import blf_range_only_scalar
from twin.errors import ScenarioError
from twin.scenario import load_scenario
from twin.scenario.design import blf_params_for
from twin.sim.compiled.glue import law_constants
from twin.sim.loop import run_scenario

from .conftest import PAPER_MULTI, requires_compiled_loop

RADIO = {"duration_s": 4.0, "ranging.source": "radio", "ranging.latency_s": 0.005,
         "ranging.rate_hz": 50.0, "ranging.noise_std_m": 0.2, "estimator.kind": "kalman",
         "robot.range_m": 1.0, "robot.bearing_deg": 125.0, "seed": 7}
"""A short radio + Kalman run at 20 cm of noise that enters C_a within its 4 s."""


def _scenario(**changes):
    return load_scenario(PAPER_MULTI, {**RADIO, **changes})


def _run(**changes):
    return run_scenario(_scenario(**changes)).trace.view()


def _fed(trace) -> np.ndarray:
    """The ticks whose (r, rdot) reached the law: from the first with a law output on (every tick
    has a new MoCap frame here: 100 Hz frames, 50 Hz loop)."""
    return np.flatnonzero(np.isfinite(trace["eta"]))


def _law_eta(scenario, r, rdot) -> np.ndarray:
    params = blf_params_for(scenario)
    return np.array([blf_range_only_scalar(a, b, params)[1] for a, b in zip(r, rdot, strict=True)])


@pytest.mark.parametrize(("changes", "key", "rule"), [
    ({"ablation.mode": "noise_only"}, "ablation.mode", "must be one of"),
    ({"ablation.mode": 3}, "ablation.mode", "must be"),
    ({"ablation.delay_s": 0.2}, "ablation.delay_s", 'read only by ablation.mode = "delay_only"'),
    ({"ablation.mode": "range_noise_only", "ablation.delay_s": 0.2}, "ablation.delay_s",
     "read only by"),
    ({"ablation.mode": "delay_only", "ablation.delay_s": -0.1}, "ablation.delay_s",
     "must be in [0, duration_s = 4)"),
    ({"ablation.mode": "delay_only", "ablation.delay_s": 4.0}, "ablation.delay_s", "must be in"),
    ({"ablation.lag_s": 0.1}, "ablation.lag_s", "unknown"),
    ({"controller.barrier_floor": 0.0}, "controller.barrier_floor", "must be in (0, 1)"),
    ({"controller.barrier_floor": 1.0}, "controller.barrier_floor", "must be in (0, 1)"),
    ({"controller.barrier_floor": "high"}, "controller.barrier_floor", "must be a number"),
    ({"controller.law": "cao", "controller.barrier_floor": 0.1}, "controller.barrier_floor",
     'read only by law = "blf"'),
])
def test_bad_ablation_and_floor_keys_name_the_key_value_and_rule(changes, key, rule):
    with pytest.raises(ScenarioError) as caught:
        _scenario(**changes)
    assert caught.value.key == key
    assert rule in str(caught.value)


def test_a_bad_ablation_key_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(PAPER_MULTI), "--out", str(out), "--set", "duration_s=2",
                 "--set", "ablation.mode=delay_only", "--set", "ablation.delay_s=-1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert err.count("\n") == 0 and "ablation.delay_s" in err and "-1" in err


def test_off_by_default_and_nothing_added_to_the_resolved_scenario():
    plain = _scenario()
    assert not plain.ablation.active and plain.ablation.mode == "none"
    assert "ablation" not in plain.resolved
    assert "barrier_floor" not in plain.resolved["controller"]
    ablated = _scenario(**{"ablation.mode": "delay_only", "ablation.delay_s": 0.3})
    assert ablated.resolved["ablation"] == {"mode": "delay_only", "delay_s": 0.3}


def test_range_noise_only_gives_the_law_the_true_rate_and_the_filter_range():
    scenario = _scenario(**{"ablation.mode": "range_noise_only"})
    trace = run_scenario(scenario).trace.view()
    k = _fed(trace)
    assert k.size > 150
    np.testing.assert_allclose(trace["range_rate_est_mps"][k], trace["range_rate_true_mps"][k],
                               rtol=0, atol=1e-12)
    # the law's r is the filter's, not the truth: eta from the true pair is not what it computed
    truth_eta = _law_eta(scenario, trace["range_m"][k], trace["range_rate_true_mps"][k])
    assert np.nanmax(np.abs(trace["eta"][k] - truth_eta)) > 0.01
    plain = _run()
    assert np.nanmax(np.abs(plain["range_rate_est_mps"][k] - plain["range_rate_true_mps"][k])) \
        > 0.05  # without the ablation the filter's rdot is not the truth


def test_rate_noise_only_gives_the_law_the_true_range_and_the_filter_rate():
    scenario = _scenario(**{"ablation.mode": "rate_noise_only"})
    trace = run_scenario(scenario).trace.view()
    k = _fed(trace)
    rdot = trace["range_rate_est_mps"][k]
    assert np.max(np.abs(rdot - trace["range_rate_true_mps"][k])) > 0.05  # the filter's rdot
    expected = _law_eta(scenario, trace["range_m"][k], rdot)
    np.testing.assert_allclose(trace["eta"][k], expected, rtol=0, atol=1e-9)


def test_delay_only_gives_the_law_the_truth_delay_s_earlier():
    delay = 0.2
    scenario = _scenario(**{"ablation.mode": "delay_only", "ablation.delay_s": delay})
    trace = run_scenario(scenario).trace.view()
    k = _fed(trace)
    t = trace["t_s"][k]
    r_then = np.interp(t - delay, t, trace["range_m"][k])
    rdot_then = np.interp(t - delay, t, trace["range_rate_true_mps"][k])
    np.testing.assert_allclose(trace["range_rate_est_mps"][k], rdot_then, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trace["eta"][k], _law_eta(scenario, r_then, rdot_then),
                               rtol=0, atol=1e-9)
    late = t > t[0] + delay
    lag = np.abs(trace["range_rate_est_mps"][k][late] - trace["range_rate_true_mps"][k][late])
    assert lag.max() > 0.02  # it really is late: not the present truth


def test_an_ablated_run_says_so_and_repeats_bit_for_bit(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), "--set", "duration_s=3",
                 "--set", "ablation.mode=rate_noise_only", "--set", "ranging.source=radio",
                 "--set", "estimator.kind=kalman", "--set", "ranging.noise_std_m=0.1"]) in (0, 1)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ablation"] == {"mode": "rate_noise_only", "delay_s": 0.0}
    assert summary["timing"]["engine"] == "python"
    assert "ablation" in (out / "scenario.toml").read_text()
    changes = {"ablation.mode": "delay_only", "ablation.delay_s": 0.1}
    a, b = _run(**changes), _run(**changes)
    assert all(np.array_equal(a[name], b[name], equal_nan=True) for name in a)
    assert "ablation" not in run_scenario(_scenario(duration_s=1.0)).summary


@requires_compiled_loop
def test_the_compiled_loop_refuses_an_ablated_scenario():
    mocap = load_scenario(PAPER_MULTI, {"duration_s": 1.0, "ablation.mode": "range_noise_only"})
    with pytest.raises(ScenarioError) as caught:
        run_scenario(mocap, engine="compiled")
    assert "ablation" in str(caught.value)
    auto = run_scenario(mocap)
    assert auto.summary["timing"]["engine"] == "python"
    assert "ablation.mode 'range_noise_only'" in auto.summary["timing"]["engine_reason"]


@requires_compiled_loop
def test_a_non_default_barrier_floor_reaches_both_loops_alike():
    base = {"duration_s": 10.0, "robot.range_m": 1.3, "robot.bearing_deg": 42.0}
    floor = load_scenario(PAPER_MULTI, {**base, "controller.barrier_floor": 0.2})
    params = blf_params_for(floor)
    assert params.barrier_floor == 0.2
    assert law_constants(params).floor_ == 0.2 * params.delta**2  # what configures the C code
    compiled = run_scenario(floor, engine="compiled")
    python = run_scenario(floor, engine="python")
    assert compiled.summary["timing"]["engine"] == "compiled"
    assert compiled.summary["law"]["params"]["barrier_floor"] == 0.2
    assert compiled.summary["certificate"]["barrier_floor"] == 0.2
    vc, vp = compiled.trace.view(), python.trace.view()
    assert [n for n in vc if not np.array_equal(vc[n], vp[n], equal_nan=True)] == []
    default = run_scenario(load_scenario(PAPER_MULTI, base), engine="compiled").trace.view()
    assert not np.array_equal(default["range_m"], vc["range_m"])  # the floor acted here


@pytest.mark.parametrize("command", ["lab", "dryrun"])
@pytest.mark.parametrize(("setting", "key"), [
    (["ablation.mode=rate_noise_only"], "ablation.mode"),
    (["ideal=true"], "ideal"),
])
def test_the_lab_path_refuses_what_only_the_offline_twin_runs(command, setting, key, tmp_path,
                                                              capsys):
    """``twin lab`` / ``twin dryrun`` would run an ablated or ideal scenario without it (the lab
    has no truth, its robot takes integer speeds): one line naming the key, exit 2, no folder,
    before any connection."""
    out = tmp_path / "out"
    args = [command, str(PAPER_MULTI), "--out", str(out)]
    for item in setting:
        args += ["--set", item]
    if command == "lab":
        args += ["--qtm", "127.0.0.1:9", "--robot", "127.0.0.1:9"]
    code = main(args)
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert err.count("\n") == 0 and key in err and "offline only" in err
