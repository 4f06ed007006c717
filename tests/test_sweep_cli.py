"""``twin sweep`` end to end on short twin runs: files, counts, exit status, resume, Ctrl-C."""

from __future__ import annotations

import csv
import json
import os
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.polling import poll_until
from twin.cli import main
from twin.paths import DEFAULT_SCENARIO, REPO_ROOT

TWIN = [str(Path(sys.executable).with_name("twin"))]


def write_sweep(tmp_path: Path, body: str, name: str = "short.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'base = "{DEFAULT_SCENARIO}"\n' + body, encoding="utf-8")
    return path


SHORT = """runs = 3
seed = 21
[set]
duration_s = 2.0
[grid]
"controller.kappa" = [0.015, 0.05]
[random]
"robot.range_m" = [0.45, 1.6]
"robot.bearing_deg" = [5.0, 175.0]
"""


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize(
    ("body", "key"),
    [
        ("[grdi]\n", "grdi"),
        ('[grid]\n"controller.kappa" = []\n', "grid.controller.kappa"),
        ('runs = 2\n[random]\n"robot.range_m" = [1.5, 1.0]\n', "random.robot.range_m"),
        ('[set]\n"controller.kapa" = 0.1\n', "set.controller.kapa"),
    ],
)
def test_bad_sweep_files_exit_2_with_one_line(tmp_path, capsys, body, key):
    out = tmp_path / "out"
    code = main(["sweep", str(write_sweep(tmp_path, body)), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"twin: error: {key} = ")
    assert not (out / "results.csv").exists()


def test_bad_workers_exit_2(tmp_path, capsys):
    assert main(["sweep", str(write_sweep(tmp_path, SHORT)), "--workers", "0"]) == 2
    assert "--workers = 0" in capsys.readouterr().err


def test_out_that_cannot_be_a_folder_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["sweep", str(write_sweep(tmp_path, SHORT)), "--out", str(blocker / "out")]) == 2
    assert capsys.readouterr().err.startswith("twin: error: --out = ")


def test_sweep_writes_table_json_and_report(tmp_path):
    out = tmp_path / "out"
    code = main(["sweep", str(write_sweep(tmp_path, SHORT)), "--out", str(out), "--workers", "2",
                 "--quiet"])
    summary = json.loads((out / "sweep.json").read_text())
    rows = read_rows(out / "results.csv")
    clean = summary["violations_certified"] == 0 and summary["failed_runs"] == 0
    assert code == (0 if clean else 1)
    assert [int(r["run"]) for r in rows] == list(range(6)) == list(range(summary["runs"]))
    assert list(rows[0])[:5] == ["run", "seed", "controller.kappa", "robot.range_m",
                                 "robot.bearing_deg"]
    # sweep.json counts are the table's
    ok = [r for r in rows if r["status"] == "ok"]
    assert summary["failed_runs"] == len(rows) - len(ok)
    assert summary["certified"] == sum(r["certified"] == "true" for r in rows)
    assert summary["violations_certified"] == sum(
        r["certified"] == "true" and r["safe"] == "false" for r in ok)
    assert summary["violations_uncertified"] == sum(
        r["certified"] != "true" and r["safe"] == "false" for r in ok)
    done = [float(r["min_range_m"]) for r in ok]
    assert summary["worst_closest_approach_m"] == min(done)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    report = (out / "report.md").read_text()
    assert summary["finding"] in report
    for name in ("plane.png", "closest_approach.png", "aux_entries.png", "by_grid.png"):
        assert (out / name).stat().st_size > 5000
    assert (out / "sweep.toml").read_text() == (tmp_path / "short.toml").read_text()


def test_one_and_two_workers_give_identical_tables_and_resume_adds_nothing(tmp_path, capsys):
    sweep = write_sweep(tmp_path, SHORT)
    main(["sweep", str(sweep), "--out", str(tmp_path / "one"), "--workers", "1", "--quiet",
          "--executor", "process"])
    main(["sweep", str(sweep), "--out", str(tmp_path / "two"), "--workers", "2", "--quiet",
          "--executor", "process"])
    first = (tmp_path / "one" / "results.csv").read_bytes()
    assert first == (tmp_path / "two" / "results.csv").read_bytes()
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "one"), "--quiet"]) == 2
    assert "--resume" in capsys.readouterr().err
    main(["sweep", str(sweep), "--out", str(tmp_path / "one"), "--resume", "--quiet"])
    assert (tmp_path / "one" / "results.csv").read_bytes() == first
    execution = json.loads((tmp_path / "one" / "sweep.json").read_text())["execution"]
    assert execution["runs_this_session"] == 0


def test_reproduce_command_of_a_row_gives_the_same_summary(tmp_path):
    out = tmp_path / "out"
    sweep = write_sweep(tmp_path, SHORT.replace("runs = 3", "runs = 1"))
    main(["sweep", str(sweep), "--out", str(out), "--quiet"])
    row = read_rows(out / "results.csv")[1]
    summary = json.loads((out / "sweep.json").read_text())
    from twin.sweeps.report import reproduce_command
    from twin.sweeps.spec import expand, load_sweep

    spec = load_sweep(sweep)
    command = reproduce_command(spec, expand(spec)[1])
    assert summary["runs"] == 2
    run_dir = tmp_path / "again"
    args = [*shlex.split(command)[1:], "--out", str(run_dir), "--no-record", "--no-expect",
            "--quiet"]
    assert main(args) in (0, 1)
    again = json.loads((run_dir / "summary.json").read_text())
    assert repr(again["min_range_m"]) == row["min_range_m"]
    assert str(again["seed"]) == row["seed"]


def test_ctrl_c_leaves_a_consistent_table_and_resume_finishes_it(tmp_path):
    body = SHORT.replace("runs = 3", "runs = 6").replace("duration_s = 2.0", "duration_s = 6.0")
    sweep = write_sweep(tmp_path, body)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*TWIN, "sweep", str(sweep), "--out", str(out), "--workers", "2", "--executor", "process"],
        cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )
    table = out / "results.csv"
    poll_until(lambda: table.exists() and len(read_rows(table)) >= 2, 120,
               "two rows in results.csv", every_s=0.1)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal sends: the whole foreground group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    rows = read_rows(table)
    assert 2 <= len(rows) < 12
    assert [int(r["run"]) for r in rows] == sorted(int(r["run"]) for r in rows)
    assert all(r["status"] in ("ok", "error", "failed") for r in rows)
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["runs"] == len(rows) and not summary["complete"]
    assert main(["sweep", str(sweep), "--out", str(out), "--resume", "--quiet"]) in (0, 1)
    final = read_rows(table)
    assert [int(r["run"]) for r in final] == list(range(12))
    by_run = {r["run"]: r for r in final}
    assert all(by_run[r["run"]] == r for r in rows)


def test_record_writes_run_folders_and_the_same_table(tmp_path):
    sweep = write_sweep(tmp_path, SHORT.replace("runs = 3", "runs = 1"))
    main(["sweep", str(sweep), "--out", str(tmp_path / "plain"), "--quiet"])
    main(["sweep", str(sweep), "--out", str(tmp_path / "rec"), "--record", "--quiet"])
    plain = (tmp_path / "plain" / "results.csv").read_bytes()
    assert (tmp_path / "rec" / "results.csv").read_bytes() == plain
    for index in (0, 1):
        folder = tmp_path / "rec" / "runs" / f"run-{index:06d}"
        names = {p.name for p in folder.iterdir()}
        assert {"summary.json", "trace.csv", "run.rrd", "run.mcap"} <= names
    assert not (tmp_path / "plain" / "runs").exists()


def test_the_retired_batched_executor_is_refused_before_any_run(tmp_path, capsys):
    sweep = write_sweep(tmp_path, SHORT)
    out = tmp_path / "batched"
    assert main(["sweep", str(sweep), "--out", str(out), "--quiet", "--executor", "batched"]) == 2
    err = capsys.readouterr().err
    assert "--executor = 'batched'" in err and "retired" in err
    assert not (out / "results.csv").exists()
