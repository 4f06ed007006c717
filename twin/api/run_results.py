"""``run`` and ``load_run``: one scenario's run as a Python object (``Run``).

A ``Run`` holds the summary, the trace as a pandas DataFrame (one row per controller tick,
the columns of ``twin.trace.columns`` with their units in their names), the events, the
scenario that ran and, when the run was written, its folder. ``run(scenario, out=...)`` goes
through the very code ``twin run`` does (the run folder, its sinks, ``summary.json``); with no
``out`` the run stays in memory, with the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twin.api.scenarios import load_scenario
from twin.api.summary import Summary
from twin.errors import RunFolderError
from twin.scenario import Scenario

if TYPE_CHECKING:
    import pandas as pd

EVENT_COLUMNS = ("t_s", "kind", "message")


@dataclass(frozen=True)
class Run:
    """One run: ``summary``, ``trace`` (DataFrame), ``events`` (DataFrame: t_s [s], kind,
    message), ``scenario`` and ``out`` (the run folder, or None for a run kept in memory)."""

    summary: Summary
    trace: pd.DataFrame = field(repr=False)
    events: pd.DataFrame = field(repr=False)
    scenario: Scenario = field(repr=False)
    out: Path | None = None

    def __repr__(self) -> str:
        s = self.summary
        where = f", out={str(self.out)!r}" if self.out else ""
        return (f"Run({self.scenario.name!r}, status={s.status!r}, safe={s.safe}, "
                f"min_range_m={_short(s.min_range_m)}, aux_entries={s.aux_entries}, "
                f"ticks={len(self.trace)}{where})")

    def plot(self) -> list[Any]:
        """The paper's figures of this run as matplotlib ``Figure`` objects (trajectory;
        range, bearing and control; diagnostics), as ``twin plot`` draws them."""
        from twin.recording.plots import RunGeometry, run_figures

        geometry = RunGeometry.from_scenario(self.scenario.resolved)
        return run_figures(self.trace_columns(), geometry, self.summary.data)

    def show(self, width: int = 1000, height: int = 640) -> Any:
        """The rerun viewer inline in a notebook (needs ``run.rrd``: ``run(..., record=True)``)."""
        from twin.api.viewer import show_recording

        if self.out is None or not (self.out / "run.rrd").exists():
            raise RunFolderError("out", self.out,
                                 "this run has no run.rrd: run it with out=... and record=True")
        return show_recording(self.out / "run.rrd", width, height)

    def trace_columns(self) -> dict[str, Any]:
        """The trace as numpy columns (bool columns as bool)."""
        return {name: self.trace[name].to_numpy() for name in self.trace.columns}


def _short(value: Any) -> str:
    return f"{value:.4f}" if isinstance(value, float) and math.isfinite(value) else str(value)


def run(scenario: Scenario | str | Path, out: str | Path | None = None, record: bool = False,
        engine: str = "auto", overwrite: bool = False) -> Run:
    """Run a scenario headless, as ``twin run`` does.

    Args:
        scenario: a ``Scenario`` (``load_scenario``), a scenario file or a shipped name.
        out: the run folder to write (summary.json, trace.csv, scenario.toml and, with
            ``record``, run.rrd and run.mcap); None keeps the run in memory.
        record: also write run.rrd and run.mcap (needs ``out``).
        engine: "auto" (the C loop where it covers the scenario and is current), "compiled"
            or "python"; ``summary.timing`` says which ran and why.
        overwrite: reuse a folder an earlier twin run wrote (as ``--overwrite``).

    Returns:
        The ``Run``. A run that fails in the loop still returns, with ``summary.status ==
        "error"``; bad input raises ``ScenarioError`` before any work.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    from twin.sim.engine import engine_choice

    engine_choice(scenario, engine)  # a refusal comes before any folder exists
    if out is None:
        if record:
            raise RunFolderError("record", record,
                                 "writes run.rrd and run.mcap into a folder: give out")
        return _in_memory(scenario, engine)
    from twin.recording.execute import execute
    from twin.recording.run_folder import prepare_run_dir

    folder = prepare_run_dir(scenario, Path(out), overwrite=overwrite)
    execute(scenario, folder, record=record, recorder="inline", engine=engine)
    return load_run(folder)


def _in_memory(scenario: Scenario, engine: str) -> Run:
    import pandas as pd

    from twin.recording.run_folder import disk_verdict
    from twin.sim.loop import run_scenario

    result = run_scenario(scenario, (), engine)
    trace = pd.DataFrame({name: column.copy() for name, column in result.trace.view().items()})
    events = pd.DataFrame([(e.t_s, e.kind, e.message) for e in result.trace.events],
                          columns=list(EVENT_COLUMNS))
    return Run(Summary.of(disk_verdict(result.summary)), trace, events, scenario)


def load_run(path: str | Path) -> Run:
    """A run folder that ``twin run`` (or ``run(..., out=...)``) wrote, as a ``Run``.

    The trace is read from trace.csv with the trace's own reader (exact floats, bool columns as
    bool), the events from run.mcap when
    the run was recorded (an empty table otherwise), the scenario from its resolved copy.
    ``RunFolderError`` names what is missing.
    """
    import json

    import pandas as pd

    from twin.recording.csv_sink import read_trace_csv

    folder = Path(path)
    needed = [folder / name for name in ("summary.json", "trace.csv", "scenario.toml")]
    missing = [p.name for p in needed if not p.exists()]
    if missing:
        raise RunFolderError("path", str(folder),
                             f"not a finished run folder (no {', '.join(missing)})")
    summary = Summary.of(json.loads((folder / "summary.json").read_text()))
    trace = pd.DataFrame(read_trace_csv(folder / "trace.csv"))  # exact floats, the trace's dtypes
    return Run(summary, trace, _recorded_events(folder), load_scenario(folder / "scenario.toml"),
               folder)


def _recorded_events(folder: Path) -> pd.DataFrame:
    import pandas as pd

    rows: list[tuple[float, str, str]] = []
    if (folder / "run.mcap").exists():
        from twin.recording.readback_mcap import read_mcap

        rows = [(e.t_ns * 1e-9, e.kind, e.message) for e in read_mcap(folder / "run.mcap").events]
    return pd.DataFrame(rows, columns=list(EVENT_COLUMNS))
