"""``twin sweep --scheduler`` on a Dask LocalCluster on loopback: the same table as a local run."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from twin.cli import main
from twin.paths import DEFAULT_SCENARIO
from twin.sweeps.execute import DaskExecutor, execute_run, run_sweep
from twin.sweeps.spec import SweepError, expand, load_sweep
from twin.sweeps.table import ResultsTable, columns_for

SWEEP = """runs = 2
seed = 33
[set]
duration_s = 2.0
[grid]
"controller.rate_hz" = [25.0, 50.0]
[random]
"robot.range_m" = [0.45, 1.6]
"robot.bearing_deg" = [5.0, 175.0]
"""


@pytest.fixture(scope="module")
def cluster():
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as local:
        yield local


@pytest.fixture
def sweep(tmp_path) -> Path:
    path = tmp_path / "dask.toml"
    path.write_text(f'base = "{DEFAULT_SCENARIO}"\n' + SWEEP, encoding="utf-8")
    return path


def test_dask_table_is_identical_to_the_local_one(tmp_path, sweep, cluster):
    on_dask, local = tmp_path / "dask", tmp_path / "local"
    code = main(["sweep", str(sweep), "--out", str(on_dask), "--scheduler",
                 cluster.scheduler_address, "--quiet"])
    assert code in (0, 1)
    main(["sweep", str(sweep), "--out", str(local), "--workers", "2", "--quiet",
          "--executor", "process"])
    table = (on_dask / "results.csv").read_bytes()
    assert table == (local / "results.csv").read_bytes()
    assert table.count(b"\n") == 1 + 4
    assert b",failed," not in table
    execution = json.loads((on_dask / "sweep.json").read_text())["execution"]
    assert execution["executor"] == "dask" and execution["workers"] == 2


def test_dask_records_a_run_that_raises(tmp_path, sweep, cluster):
    spec = load_sweep(sweep)
    broken = [dataclasses.replace(r, base=str(tmp_path / "gone.toml")) for r in expand(spec)]
    table = ResultsTable.open(tmp_path / "results.csv", columns_for(spec), resume=False)
    run_sweep(broken, table, DaskExecutor(cluster.scheduler_address), execute_run)
    rows = table.rows()
    assert [r["run"] for r in rows] == [0, 1, 2, 3]
    assert all(r["status"] == "failed" and "gone.toml" in r["error"] for r in rows)


def test_unreachable_scheduler_is_an_input_error(tmp_path, sweep):
    spec = load_sweep(sweep)
    table = ResultsTable.open(tmp_path / "results.csv", columns_for(spec), resume=False)
    with pytest.raises(SweepError) as info:
        run_sweep(expand(spec), table, DaskExecutor("tcp://127.0.0.1:9", timeout_s=2.0))
    assert info.value.key == "--scheduler"
