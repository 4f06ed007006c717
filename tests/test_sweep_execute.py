"""Executors and run_sweep: same table for 1 or N workers, failures recorded, interrupt and resume.

Most tests map a cheap real run function (the paper's ideal polar kinematics,
``simulate_reference``, for 2 s) so they stay fast; the last ones run the MuJoCo twin itself.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from twin.control.certificate import certify
from twin.control.reference import simulate_reference
from twin.paths import DEFAULT_SCENARIO
from twin.scenario import load_scenario
from twin.sweeps.execute import (
    ProcessExecutor,
    SerialExecutor,
    SweepInterruptedError,
    WorkerLostError,
    base_row,
    certificate_fields,
    describe,
    execute_run,
    guarded,
    make_executor,
    run_sweep,
    summary_fields,
)
from twin.sweeps.spec import RunSpec, expand, load_sweep
from twin.sweeps.table import ResultsTable, columns_for

FAILING_RUN = 2


def reference_run(run: RunSpec) -> dict:
    """A real, cheap run: the ideal closed loop of the paper for the run's scenario (2 s)."""
    if run.index == FAILING_RUN:
        raise RuntimeError(f"run {run.index} fails on purpose")
    s = load_scenario(run.base, run.override_map())
    c = s.controller
    cert = certify(s.circles, s.robot.speed_mps, c.delta, c.kappa, s.initial_range_m,
                   s.initial_bearing_rad)
    ref = simulate_reference("blf", s.circles, s.robot.speed_mps, s.initial_range_m,
                             s.initial_bearing_rad, 2.0, delta=c.delta, kappa=c.kappa, dt_s=0.01)
    row = base_row(run)
    row.update(certificate_fields(cert), initial_range_m=s.initial_range_m,
               initial_bearing_rad=s.initial_bearing_rad)
    row.update(status="ok", error=None, min_range_m=float(ref.min_range_m),
               aux_entries=int(ref.aux_entries), safe=bool(ref.min_range_m >= s.circles.safety_m))
    return row


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "ref.toml"
    path.write_text(
        f'base = "{DEFAULT_SCENARIO}"\nruns = 6\nseed = 9\n'
        '[grid]\n"controller.kappa" = [0.015, 0.05]\n'
        '[random]\n"robot.range_m" = [0.75, 1.9]\n"robot.bearing_deg" = [20.0, 160.0]\n'
    )
    return load_sweep(path)


def sweep_into(path: Path, spec, executor, fn=reference_run, **kwargs) -> ResultsTable:
    table = ResultsTable.open(path, columns_for(spec), resume=kwargs.pop("resume", False))
    run_sweep(expand(spec), table, executor, fn, **kwargs)
    return table


def test_serial_and_two_processes_give_identical_tables(tmp_path, spec):
    serial = sweep_into(tmp_path / "a" / "results.csv", spec, SerialExecutor())
    pooled = sweep_into(tmp_path / "b" / "results.csv", spec, ProcessExecutor(2))
    assert serial.path.read_bytes() == pooled.path.read_bytes()
    assert len(serial.rows()) == spec.total_runs == 12


def test_a_run_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path, spec):
    table = sweep_into(tmp_path / "results.csv", spec, ProcessExecutor(2))
    rows = table.rows()
    assert [r["run"] for r in rows] == list(range(12))
    failed = [r for r in rows if r["status"] != "ok"]
    assert [r["run"] for r in failed] == [FAILING_RUN]
    assert failed[0]["status"] == "failed"
    assert failed[0]["error"] == f"RuntimeError: run {FAILING_RUN} fails on purpose"
    assert all(r["status"] == "ok" for r in rows if r["run"] != FAILING_RUN)


def dies_on_run_one(run: RunSpec) -> dict:
    """A worker process that dies outright (no exception) on run 1."""
    if run.index == 1:
        os._exit(3)
    return reference_run(run)


def test_a_dead_worker_stops_the_sweep_with_whole_lines(tmp_path, spec):
    path = tmp_path / "results.csv"
    with pytest.raises(WorkerLostError):
        sweep_into(path, spec, ProcessExecutor(2), fn=dies_on_run_one)
    table = ResultsTable.open(path, columns_for(spec), resume=True)
    table.verify(expand(spec))
    assert 1 not in table.done
    assert [r["run"] for r in table.rows()] == sorted(table.done)


def stop_after(count: int):
    def on_row(row, progress):
        if progress.done - progress.failed >= count and progress.done >= count:
            raise KeyboardInterrupt

    return on_row


@pytest.mark.parametrize("executor", [SerialExecutor(), ProcessExecutor(2)], ids=["serial", "pool"])
def test_interrupt_then_resume_gives_the_uninterrupted_table(tmp_path, spec, executor):
    full = sweep_into(tmp_path / "full" / "results.csv", spec, SerialExecutor())
    path = tmp_path / "part" / "results.csv"
    with pytest.raises(SweepInterruptedError):
        sweep_into(path, spec, executor, on_row=stop_after(5))
    partial = ResultsTable.open(path, columns_for(spec), resume=True)
    partial.verify(expand(spec))
    before = set(partial.done)
    assert 5 <= len(before) < 12
    seen = []
    run_sweep(expand(spec), partial, executor, reference_run,
              on_row=lambda row, progress: seen.append(row["run"]))
    assert sorted(seen) == sorted(set(range(12)) - before)
    assert path.read_bytes() == full.path.read_bytes()


def test_resume_runs_only_the_missing_runs(tmp_path, spec):
    path = tmp_path / "results.csv"
    with pytest.raises(SweepInterruptedError):
        sweep_into(path, spec, SerialExecutor(), on_row=stop_after(4))
    table = ResultsTable.open(path, columns_for(spec), resume=True)
    before = set(table.done)
    seen = []
    run_sweep(expand(spec), table, SerialExecutor(), reference_run,
              on_row=lambda row, progress: seen.append(row["run"]))
    assert set(seen) == set(range(12)) - before
    assert len(seen) == len(set(seen))


def test_progress_counts(tmp_path, spec):
    updates = []
    table = sweep_into(tmp_path / "results.csv", spec, SerialExecutor(),
                       on_row=lambda row, progress: updates.append(progress))
    assert [u.done for u in updates] == list(range(1, 13))
    assert updates[-1].total == 12 and updates[-1].failed == 1
    breached = [r for r in table.rows() if r["status"] == "ok" and r["safe"] is False]
    assert updates[-1].breached == len(breached)


def test_guarded_turns_exceptions_into_failed_rows():
    run = RunSpec(4, 123, str(DEFAULT_SCENARIO), (("controller.kappa", 0.01),), ())
    row = guarded(reference_run, RunSpec(FAILING_RUN, 1, run.base, (), ()))
    assert row["status"] == "failed" and row["run"] == FAILING_RUN and "on purpose" in row["error"]
    assert describe(ValueError("a\nb")) == "ValueError: a | b"
    assert base_row(run) == {"run": 4, "seed": 123, "controller.kappa": 0.01, "status": "failed"}


def test_make_executor():
    assert isinstance(make_executor(1), SerialExecutor)
    assert isinstance(make_executor(3), ProcessExecutor) and make_executor(3).workers == 3
    assert make_executor(None).workers >= 1
    assert make_executor(2, "tcp://127.0.0.1:1").name == "dask"


def test_summary_fields_maps_status_and_expectations():
    summary = {"status": "ok", "error": None, "min_range_m": 0.5, "safe": True, "aux_entries": 1,
               "expectations": [{"pass": True}, {"pass": False}], "timing": {"wall_s": 1.0}}
    fields = summary_fields(summary)
    assert fields["status"] == "ok" and fields["expectations_ok"] is False
    assert "timing" not in fields  # wall time would make tables differ between machines
    assert summary_fields({**summary, "status": "error", "error": "diverged"})["status"] == "error"


# ----------------------------------------------------------------------------- the real twin


def short_spec(tmp_path, runs: int = 2) -> Path:
    path = tmp_path / "short.toml"
    path.write_text(
        f'base = "{DEFAULT_SCENARIO}"\nruns = {runs}\nseed = 1\n[set]\nduration_s = 2.0\n'
        '[random]\n"robot.range_m" = [0.9, 1.4]\n'
    )
    return path


def test_execute_run_on_the_twin_agrees_with_the_certificate(tmp_path):
    from twin.scenario.design import certificate_for
    from twin.sim.loop import run_scenario

    spec = load_sweep(short_spec(tmp_path, runs=1))
    run = expand(spec)[0]
    row = execute_run(run)
    assert row["status"] == "ok", row.get("error")
    scenario = load_scenario(run.base, run.override_map())
    certificate = certificate_for(scenario)
    assert row["certified"] == certificate.certified
    summary = run_scenario(scenario).summary
    assert row["certified"] == summary["certificate"]["certified"]
    assert row["min_range_m"] == summary["min_range_m"]
    assert row["aux_entries"] == summary["aux_entries"]
    assert row["seed"] == summary["seed"] == run.seed
    assert math.isclose(row["initial_range_m"], dict(run.swept)["robot.range_m"], abs_tol=1e-12)


def test_execute_run_records_a_bad_run_as_failed(tmp_path):
    run = RunSpec(0, 5, str(tmp_path / "missing.toml"), (), (("seed", 5),))
    row = execute_run(run)
    assert row["status"] == "failed" and "missing.toml" in row["error"]
