"""The Python API (``import twin``) against the command line: same scenario, summary and table."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import twin
from twin.cli import main
from twin.paths import REPO_ROOT, SCENARIOS_DIR
from twin.recording.csv_sink import read_trace_csv
from twin.scenario import load_scenario as load_scenario_file

from .conftest import PAPER_MULTI

SHORT = {"duration_s": 6}


def _without_timing(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "timing"}


def test_importing_twin_loads_neither_numpy_nor_mujoco_nor_rerun():
    code = ("import sys, twin; heavy = [m for m in ('numpy', 'mujoco', 'rerun', 'pandas') "
            "if m in sys.modules]; assert not heavy, heavy; print(sorted(twin.__all__))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "'run'" in done.stdout and "'sweep'" in done.stdout


def test_help_lists_the_api():
    done = subprocess.run([sys.executable, "-c", "import twin; help(twin)"], capture_output=True,
                          text=True, timeout=120, env={"PAGER": "cat", "PATH": ""})
    assert done.returncode == 0, done.stderr
    for name in ("load_scenario", "run", "sweep", "check", "load_run"):
        assert name in done.stdout


def test_load_scenario_is_the_cli_loader_with_python_values():
    api = twin.load_scenario(PAPER_MULTI, set={"controller.kappa": 0.05, "duration_s": 40},
                             unset=["description"])
    cli = load_scenario_file(PAPER_MULTI, ["unset:description", "controller.kappa=0.05",
                                           "duration_s=40"])
    assert api.resolved == cli.resolved and api == cli
    assert twin.load_scenario("paper_multi_entry") == load_scenario_file(PAPER_MULTI)


def test_replace_takes_dotted_keys_and_validates_like_set(capsys):
    s = twin.load_scenario(PAPER_MULTI)
    assert s.replace({"controller.kappa": 0.05}).controller.kappa == 0.05
    assert s.replace(duration_s=7).duration_s == 7 and s.duration_s == 150
    with pytest.raises(twin.ScenarioError) as api_error:
        s.replace({"controller.rate_hz": 0})
    assert main(["check", str(PAPER_MULTI), "--set", "controller.rate_hz=0"]) == 2
    assert str(api_error.value) in capsys.readouterr().err
    assert api_error.value.key == "controller.rate_hz"


def test_run_in_memory_gives_the_summary_and_trace_of_twin_run(tmp_path):
    scenario = twin.load_scenario(PAPER_MULTI, set=SHORT)
    result = twin.run(scenario)
    assert main(["run", str(PAPER_MULTI), "--set", "duration_s=6", "--out", str(tmp_path / "c"),
                 "--no-record", "--no-expect", "--quiet"]) == 0
    cli_summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert _without_timing(result.summary.to_dict()) == _without_timing(cli_summary)
    assert result.summary.timing["engine"] == cli_summary["timing"]["engine"]
    cli_trace = read_trace_csv(tmp_path / "c" / "trace.csv")
    assert list(result.trace.columns) == list(cli_trace)
    for name, column in cli_trace.items():
        assert result.trace[name].dtype == column.dtype, name
        np.testing.assert_array_equal(result.trace[name].to_numpy(), column)
    assert result.out is None and len(result.trace) == result.summary.ticks
    assert set(result.events["kind"]) >= {"barrier_breach", "aux_entry"}


def test_run_into_a_folder_and_load_run_read_what_twin_run_wrote(tmp_path):
    written = twin.run(twin.load_scenario(PAPER_MULTI, set=SHORT), out=tmp_path / "a",
                       record=True)
    again = twin.load_run(tmp_path / "a")
    assert written.out == tmp_path / "a" and again.summary == written.summary
    pd.testing.assert_frame_equal(again.trace, written.trace)
    assert len(again.events) > 0 and again.events["t_s"].is_monotonic_increasing
    assert again.scenario == written.scenario
    assert [type(f).__name__ for f in again.plot()] == ["Figure"] * 3
    with pytest.raises(twin.ScenarioError, match="not a finished run folder"):
        twin.load_run(tmp_path)


def test_run_refuses_record_without_a_folder():
    with pytest.raises(twin.ScenarioError, match="record"):
        twin.run(twin.load_scenario(PAPER_MULTI, set=SHORT), record=True)


def test_check_is_twin_check(capsys):
    result = twin.check(PAPER_MULTI)
    assert main(["check", str(PAPER_MULTI), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert result.certified is True and printed["certified"] is True
    assert {k: v for k, v in printed.items() if k not in ("scenario", "source")} == \
        json.loads(json.dumps(result.data))
    assert result.certificate is not None and result.certificate.kappa == 0.015


SWEEP = """
base = "{base}"
seed = 3
[set]
duration_s = 5
[grid]
"controller.kappa" = [0.015, 0.05]
"""


def _sweep_file(tmp_path: Path, grid: str = '"controller.kappa" = [0.015, 0.05]') -> Path:
    path = tmp_path / "tiny.toml"
    text = SWEEP.format(base=SCENARIOS_DIR / "paper_multi_entry.toml")
    path.write_text(textwrap.dedent(text).replace('"controller.kappa" = [0.015, 0.05]', grid))
    return path


def test_sweep_gives_the_table_of_twin_sweep(tmp_path):
    spec = _sweep_file(tmp_path)
    result = twin.sweep(spec, out=tmp_path / "api", workers=1, progress=False)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "cli"), "--workers", "1",
                 "--quiet"]) in (0, 1)
    cli = pd.read_csv(tmp_path / "cli" / "results.csv")
    timing = [c for c in cli.columns if c.endswith("wall_s")]
    pd.testing.assert_frame_equal(result.table.drop(columns=timing), cli.drop(columns=timing))
    assert "report" in result.report().lower() or "runs" in result.report()
    assert result.scenario_of(1).controller.kappa == 0.05


def session_law(m):
    """A range-only law written in a notebook cell (registered by value)."""
    return -0.6 if m.range_m > 1.0 else -0.5


def test_a_law_object_reaches_spawned_workers_by_value(tmp_path):
    session_law.__module__ = "__main__"  # as a notebook cell defines it: not importable
    spec = _sweep_file(tmp_path, grid='"robot.bearing_deg" = [30.0, 60.0]')
    change = {"controller.law": session_law, "controller.delta": None, "controller.kappa": None}
    result = twin.sweep(spec, out=tmp_path / "law", workers=2, progress=False, set=change)
    assert (result.table["status"] == "ok").all(), result.table.get("error")
    alone = twin.run(result.scenario_of(0))
    assert alone.summary.min_range_m == pytest.approx(result.table["min_range_m"][0], abs=1e-12)


def test_a_lambda_law_is_refused_with_its_reason():
    with pytest.raises(twin.ScenarioError, match="lambda"):
        twin.load_scenario(PAPER_MULTI, set={"controller.law": lambda m: 0.0})


def test_the_notebook_runs_top_to_bottom(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    notebook = nbformat.read(REPO_ROOT / "examples" / "notebooks" / "compare_laws.ipynb", 4)
    client = nbclient.NotebookClient(notebook, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.get("output_type") == "error"]
