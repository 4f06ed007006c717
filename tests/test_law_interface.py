"""The law interface end to end: a law outside the repository under twin run / sweep / dryrun."""

from __future__ import annotations

import csv
import importlib
import json
import math
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.control.circles import Circles
from twin.errors import ScenarioError
from twin.law.record import Measurement
from twin.recording.csv_sink import read_trace_csv
from twin.scenario import load_scenario

from .law_fixtures import TWIN, env_with, write_law_package, write_scenario


@pytest.fixture
def laws(tmp_path, monkeypatch):
    folder = write_law_package(tmp_path)
    monkeypatch.syspath_prepend(str(folder))
    importlib.invalidate_caches()
    return folder


def twin(args, folder, timeout_s=300, cwd=None):
    return subprocess.run([*TWIN, *args], capture_output=True, text=True, timeout=timeout_s,
                          env=env_with(folder), cwd=cwd)


@pytest.mark.parametrize(("ref", "rule"), [
    ("nosuchmodule:law", "cannot import module 'nosuchmodule'"),
    ("math:nope", "has no attribute 'nope'"),
    ("math:pi", "'pi' is a float, not a law"),
])
def test_bad_references_exit_2_with_one_line_before_any_folder(tmp_path, laws, ref, rule):
    scenario = write_scenario(tmp_path, law=ref)
    out = tmp_path / "out"
    done = twin(["run", str(scenario), "--out", str(out)], laws, timeout_s=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "controller.law" in lines[0] and repr(ref) in lines[0] and rule in lines[0]
    assert not out.exists()


@pytest.mark.parametrize(("law", "params", "key"), [
    ("usrlaw:turn", "a = 0.5\nb = -1.0", "b must be > 0"),  # the function's check_params
    ("usrlaw:Counter", "other = 1", "needs a gain"),  # the class constructor
    ("blf", "a = 1", "must be empty"),  # built-in laws take no params table
])
def test_params_the_law_rejects_are_scenario_errors(tmp_path, laws, law, params, key):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(tmp_path, law=law, params=params))
    assert info.value.key == "controller.params" and key in info.value.rule


def test_delta_and_kappa_are_refused_for_a_user_law(tmp_path, laws):
    path = write_scenario(tmp_path)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, ["controller.delta=0.5"])
    assert info.value.key == "controller.delta"


def test_params_override_by_dotted_key(tmp_path, laws):
    scenario = load_scenario(write_scenario(tmp_path), ["controller.params.b=2.5"])
    assert dict(scenario.controller.params) == {"a": 0.5, "b": 2.5}
    assert scenario.resolved["controller"]["params"] == {"a": 0.5, "b": 2.5}


def _law_on_columns(law, cols, scenario):
    """The law applied to the trace's measurement columns, row by row."""
    c = scenario.controller
    out = np.full(cols["t_s"].size, np.nan)
    diagnostics = {name: np.full(out.size, np.nan) for name in law.diagnostics}
    for k in range(out.size):
        m = Measurement(float(cols["t_s"][k]), float(cols["loop_period_s"][k]),
                        float(cols["range_meas_m"][k]), float(cols["range_rate_est_mps"][k]),
                        math.nan, scenario.robot.speed_mps, scenario.circles, c.direction,
                        c.params)
        if not math.isfinite(m.range_m):
            continue
        omega, values = law(m)
        out[k] = omega
        for name in law.diagnostics:
            diagnostics[name][k] = values[name]
    return out, diagnostics


def test_run_command_equals_the_law_on_the_trace_columns_tick_by_tick(tmp_path, laws):
    import usrlaw

    path = write_scenario(tmp_path, duration_s=20.0)
    out = tmp_path / "run"
    done = twin(["run", str(path), "--out", str(out), "--no-expect"], laws)
    assert done.returncode == 0, done.stderr
    cols = read_trace_csv(out / "trace.csv")
    scenario = load_scenario(path)
    expected, diagnostics = _law_on_columns(usrlaw.turn, cols, scenario)
    used = ~cols["frame_lost"] & ~cols["stale"] & np.isfinite(cols["range_meas_m"])
    assert cols["frame_lost"].sum() > 5 and cols["stale"].sum() > 0  # rows to skip exist
    assert used.sum() > 0.8 * used.size
    assert np.array_equal(cols["turn_rate_cmd_radps"][used], expected[used])
    for name in ("e", "t"):
        assert np.array_equal(cols[f"law_{name}"][used], diagnostics[name][used])
    assert np.all(cols["turn_rate_cmd_radps"][cols["stale"]] == 0.0)  # the watchdog's, after
    summary = json.loads((out / "summary.json").read_text())
    assert summary["law"] == {"reference": "usrlaw:turn", "builtin": False,
                              "params": {"a": 0.5, "b": 1.5}, "diagnostics": ["e", "t"]}
    assert summary["timing"]["engine"] == "python"
    assert "covers only" in summary["timing"]["engine_reason"]
    assert summary["certificate"] is None
    copy = (out / "scenario.toml").read_text()
    assert 'law = "usrlaw:turn"' in copy and "[controller.params]" in copy


def test_a_law_that_returns_nan_ends_the_run_with_an_error_and_logs(tmp_path, laws):
    from twin.sim.loop import run_scenario

    scenario = load_scenario(write_scenario(tmp_path, law="usrlaw:bad_output", params="",
                                            duration_s=2.0))
    summary = run_scenario(scenario).summary
    assert summary["status"] == "error"
    assert "usrlaw:bad_output" in summary["error"] and "finite" in summary["error"]


def _sweep(tmp_path, folder, workers, record=False):
    path = write_scenario(tmp_path, law="usrlaw:Counter", params="gain = 0.8", duration_s=3.0,
                          name="counter.toml")
    sweep = tmp_path / "counter_sweep.toml"
    sweep.write_text(f'base = "{path}"\nruns = 3\nseed = 5\n[random]\n'
                     '"robot.range_m" = [0.6, 1.6]\n"robot.bearing_deg" = [20.0, 160.0]\n'
                     '[grid]\n"controller.params.gain" = [0.5, 1.0]\n', encoding="utf-8")
    out = tmp_path / f"sweep{workers}"
    args = ["sweep", str(sweep), "--out", str(out), "--workers", str(workers), "--quiet",
            "--executor", "process"]
    done = twin([*args, "--record"] if record else args, folder)
    assert done.returncode in (0, 1), done.stderr
    return out


def test_class_law_sweeps_identically_on_1_and_2_workers_with_one_reset_per_run(tmp_path,
                                                                               laws):
    one, two = _sweep(tmp_path, laws, 1), _sweep(tmp_path, laws, 2, record=True)
    table = (one / "results.csv").read_bytes()
    assert table == (two / "results.csv").read_bytes()
    with open(one / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 6 and all(row["status"] == "ok" for row in rows)
    runs = sorted(p for p in two.rglob("trace.csv"))
    assert len(runs) == 6
    for trace in runs:
        cols = read_trace_csv(trace)
        called = np.isfinite(cols["law_resets"])
        assert called.sum() > 100
        assert np.all(cols["law_resets"][called] == 1.0)  # reset() once, at the run's start
        calls = cols["law_calls"][called]
        assert calls[0] == 1.0 and np.all(np.diff(calls) >= 0)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_user_law_runs_on_dask_workers_started_with_it_on_pythonpath(tmp_path, laws):
    """A real cluster: ``dask scheduler`` and ``dask worker`` processes, each started with the
    law's folder on PYTHONPATH (docs/laws.md), and ``twin sweep --scheduler``."""
    dask = str(Path(sys.executable).with_name("dask"))
    address = f"tcp://127.0.0.1:{_free_port()}"
    env = env_with(laws)
    started = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port",
                                 address.rsplit(":", 1)[1], "--no-dashboard"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        started.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2",
                                         "--nthreads", "1", "--no-dashboard"], env=env,
                                        cwd=tmp_path, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL))
        from dask.distributed import Client

        with Client(address, timeout=60, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
        path = write_scenario(tmp_path, law="usrlaw:Counter", params="gain = 0.8",
                              duration_s=2.0)
        sweep = tmp_path / "dask.toml"
        sweep.write_text(f'base = "{path}"\nruns = 2\nseed = 5\n[random]\n'
                         '"robot.range_m" = [0.6, 1.6]\n', encoding="utf-8")
        done = twin(["sweep", str(sweep), "--out", str(tmp_path / "dask"), "--scheduler",
                     address, "--quiet"], laws, timeout_s=240)
        assert done.returncode in (0, 1), done.stderr
        with open(tmp_path / "dask" / "results.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
        assert len(rows) == 2 and all(row["status"] == "ok" for row in rows), rows
        execution = json.loads((tmp_path / "dask" / "sweep.json").read_text())["execution"]
        assert execution["executor"] == "dask" and execution["workers"] == 2
    finally:
        for proc in reversed(started):
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_dryrun_runs_the_user_law_in_the_lab_runner(tmp_path, laws):
    """The user's law in the lab runner against the stand-in, in virtual time (deterministic:
    a loaded machine cannot skip its ticks)."""
    from twin.clock import VirtualClock
    from twin.standin.dryrun import DryRunOptions, run_dryrun

    path = write_scenario(tmp_path, duration_s=3.0)
    out = tmp_path / "dry"
    options = DryRunOptions(str(path), (), record=False, schedule="scenario")
    run_dryrun(load_scenario(path), options, out, clock=VirtualClock())
    lab = json.loads((out / "summary.json").read_text())
    assert lab["status"] == "ok" and lab["law"]["reference"] == "usrlaw:turn"
    cols = read_trace_csv(out / "trace.csv")
    used = np.isfinite(cols["law_e"])
    assert used.sum() > 50
    assert np.allclose(cols["law_e"][used], cols["range_meas_m"][used] - 1.0, atol=0, rtol=0)


def test_check_without_certify_says_so_and_exits_1(tmp_path, laws):
    done = twin(["check", str(write_scenario(tmp_path))], laws, timeout_s=60)
    assert done.returncode == 1
    assert "no certificate for this law" in done.stdout


def test_circles_in_the_record_are_the_scenario_circles(tmp_path, laws):
    from twin.controller.controller import CircumnavigationController

    scenario = load_scenario(write_scenario(tmp_path))
    controller = CircumnavigationController(scenario)
    assert controller._record[1] == Circles(1.0, 0.7, 0.4)
    assert controller.law.names == ("e", "t")


def test_the_example_of_docs_laws_md_runs(tmp_path, monkeypatch):
    from twin.paths import REPO_ROOT
    from twin.sim.loop import run_scenario

    text = (REPO_ROOT / "docs" / "laws.md").read_text()
    source = text.split("`~/laws/pdlaw.py`:\n\n```python\n", 1)[1].split("```", 1)[0]
    folder = tmp_path / "doclaws"
    folder.mkdir()
    (folder / "pdlaw.py").write_text(source)
    monkeypatch.syspath_prepend(str(folder))
    importlib.invalidate_caches()
    scenario = load_scenario(write_scenario(tmp_path, law="pdlaw:PDLaw",
                                            params="gain = 0.5\ntau_s = 0.1", duration_s=6.0))
    result = run_scenario(scenario)
    assert result.summary["status"] == "ok", result.summary["error"]
    assert result.summary["certificate"] == {"certified": False,
                                             "reasons": ["no proof for this law"]}
    h = result.trace.view()["law_h"]
    assert np.isfinite(h).sum() > 200
