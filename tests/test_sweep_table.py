"""results.csv: append, sorted finish, resume, torn lines, and a table of another sweep refused."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twin.paths import DEFAULT_SCENARIO
from twin.sweeps.spec import RunSpec, SweepError, expand, load_sweep
from twin.sweeps.table import (
    ResultsTable,
    columns_for,
    format_cell,
    is_breach,
    is_failed,
    parse_cell,
)


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        f'base = "{DEFAULT_SCENARIO}"\nruns = 3\nseed = 5\n'
        '[grid]\n"controller.law" = ["blf", "cao"]\n[random]\n"robot.range_m" = [0.8, 1.5]\n'
    )
    return load_sweep(path)


def fake_row(run: RunSpec, **extra) -> dict:
    return {
        "run": run.index, "seed": run.seed, **dict(run.swept), "status": "ok", "certified": True,
        "certificate_reasons": ["Assumption 1 holds", "delta < Delta"],
        "min_range_m": 0.5 + run.index / 100, "safe": True, "aux_entries": 2, "error": None,
        **extra,
    }


def read_csv(path: Path) -> list[list[str]]:
    with open(path, newline="") as handle:
        return list(csv.reader(handle))


def test_header_is_run_seed_swept_verdict_summary(spec):
    columns = columns_for(spec)
    assert columns[:4] == ("run", "seed", "controller.law", "robot.range_m")
    for name in ("status", "error", "certified", "certificate_reasons", "min_range_m", "safe",
                 "aux_entries", "final_range_m", "saturated_fraction", "kappa_threshold"):
        assert name in columns
    assert len(set(columns)) == len(columns)


@pytest.mark.parametrize(
    ("column", "value"),
    [("min_range_m", 0.41234567890123456), ("aux_entries", 3), ("safe", False), ("safe", True),
     ("kappa_threshold", None), ("error", "ValueError: bad, \"quoted\""), ("controller.law", "cao"),
     ("min_range_m", -0.0)],
)
def test_cells_round_trip(column, value):
    assert parse_cell(column, format_cell(value)) == value


def test_reasons_and_multiline_errors_become_one_line():
    assert format_cell(["a", "b"]) == "a; b"
    assert format_cell("line one\nline two") == "line one | line two"


def test_rows_are_appended_as_they_finish_then_sorted(tmp_path, spec):
    runs = expand(spec)
    path = tmp_path / "out" / "results.csv"
    table = ResultsTable.open(path, columns_for(spec), resume=False)
    for run in reversed(runs):
        table.append(fake_row(run))
        # every append is a whole line on disk at once
        assert path.read_text().endswith("\n")
    lines = read_csv(path)
    assert [int(r[0]) for r in lines[1:]] == [r.index for r in reversed(runs)]
    table.finish()
    lines = read_csv(path)
    assert lines[0] == list(columns_for(spec))
    assert [int(r[0]) for r in lines[1:]] == [r.index for r in runs]
    assert not path.with_name("results.csv.tmp").exists()


def test_same_rows_in_any_order_give_identical_files(tmp_path, spec):
    runs = expand(spec)
    files = []
    for name, order in (("a", runs), ("b", list(reversed(runs))), ("c", runs[1::2] + runs[::2])):
        table = ResultsTable.open(tmp_path / name / "results.csv", columns_for(spec), resume=False)
        for run in order:
            table.append(fake_row(run))
        table.finish()
        files.append((tmp_path / name / "results.csv").read_bytes())
    assert files[0] == files[1] == files[2]


def test_existing_table_without_resume_is_refused(tmp_path, spec):
    path = tmp_path / "results.csv"
    ResultsTable.open(path, columns_for(spec), resume=False).finish()
    with pytest.raises(SweepError) as info:
        ResultsTable.open(path, columns_for(spec), resume=False)
    assert info.value.key == "--out" and "--resume" in info.value.rule


def test_resume_reads_rows_back_typed_and_skips_them(tmp_path, spec):
    runs = expand(spec)
    path = tmp_path / "results.csv"
    table = ResultsTable.open(path, columns_for(spec), resume=False)
    for run in runs[:4]:
        table.append(fake_row(run))
    table.finish()
    again = ResultsTable.open(path, columns_for(spec), resume=True)
    again.verify(runs)
    assert again.done == {0, 1, 2, 3}
    row = again.rows()[2]
    assert row["min_range_m"] == 0.52 and row["safe"] is True and row["certified"] is True
    assert row["certificate_reasons"] == "Assumption 1 holds; delta < Delta"
    again.append(fake_row(runs[1], min_range_m=9.0))  # already there: ignored
    for run in runs[4:]:
        again.append(fake_row(run))
    again.finish()
    rows = read_csv(path)[1:]
    assert [int(r[0]) for r in rows] == list(range(len(runs)))


def test_torn_last_line_is_dropped_on_resume(tmp_path, spec):
    runs = expand(spec)
    path = tmp_path / "results.csv"
    table = ResultsTable.open(path, columns_for(spec), resume=False)
    for run in runs[:3]:
        table.append(fake_row(run))
    table.finish()
    with open(path, "a") as handle:
        handle.write("3,12345,blf,0.9,ok,")  # a writer killed mid-line
    again = ResultsTable.open(path, columns_for(spec), resume=True)
    assert again.done == {0, 1, 2}
    again.append(fake_row(runs[3]))
    again.finish()
    assert [int(r[0]) for r in read_csv(path)[1:]] == [0, 1, 2, 3]


def test_table_of_another_sweep_is_refused(tmp_path, spec):
    runs = expand(spec)
    path = tmp_path / "results.csv"
    table = ResultsTable.open(path, columns_for(spec), resume=False)
    table.append(fake_row(runs[0]))
    table.finish()
    other = tmp_path / "other.toml"
    other.write_text(spec.path.read_text().replace("seed = 5", "seed = 6"))
    other_runs = expand(load_sweep(other))
    again = ResultsTable.open(path, columns_for(spec), resume=True)
    with pytest.raises(SweepError) as info:
        again.verify(other_runs)
    assert "seed" in info.value.key and "another sweep" in info.value.rule
    with pytest.raises(SweepError) as info:
        ResultsTable.open(path, ("run", "seed", "something"), resume=True)
    assert info.value.key == "results.csv header"


def test_status_predicates():
    assert is_failed({"status": "failed"}) and is_failed({"status": "error"})
    assert not is_failed({"status": "ok"})
    assert is_breach({"status": "ok", "safe": False})
    assert not is_breach({"status": "error", "safe": False})
    assert not is_breach({"status": "ok", "safe": True})


WRITER = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C as Python's default, even
# where this process inherited SIGINT ignored (a background job without job control) or blocked
# (a signal mask is inherited across exec: CI once ran the whole 13 s write uninterrupted)
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
from twin.sweeps.spec import load_sweep, expand
from twin.sweeps.table import ResultsTable, columns_for
spec = load_sweep(sys.argv[1])
runs = expand(spec)
table = ResultsTable.open(sys.argv[2], columns_for(spec), resume=False)
try:
    for i in range(100000):
        run = runs[i % len(runs)]
        row = {"run": i, "seed": run.seed, **dict(run.swept), "status": "ok",
               "error": "x" * 2000, "min_range_m": 0.5}
        table.append(row)
        if i == 20:
            print("ready", flush=True)
except KeyboardInterrupt:
    table.finish()
    print("finished", flush=True)
"""


def test_ctrl_c_during_appends_leaves_whole_sorted_lines(tmp_path, spec):
    """A real SIGINT into a process appending rows as fast as it can."""
    path = tmp_path / "results.csv"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(spec.path), str(path)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.2)
    os.kill(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert "finished" in out
    rows = read_csv(path)
    assert rows[0] == list(columns_for(spec))
    assert all(len(r) == len(rows[0]) for r in rows[1:])
    indices = [int(r[0]) for r in rows[1:]]
    assert indices == list(range(len(indices))) and len(indices) > 20
