"""Run folders: the sinks ``twin run`` writes, the folder's scenario copy and summary, and one
run into a folder (``execute``), for the CLI, sweeps that record their runs, and the dry-run."""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import tomli_w

from twin.paths import LOGS_DIR
from twin.recording.csv_sink import CsvSink
from twin.recording.recorder_process import RecorderProcess, SinkSpec
from twin.scenario import Scenario, scenario_to_dict
from twin.sim.loop import RunInterrupted, run_scenario
from twin.trace.columns import TraceSink


def default_run_dir(name: str, root: Path = LOGS_DIR) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    candidate = root / f"{name}-{stamp}"
    suffix = 1
    while candidate.exists():
        suffix += 1
        candidate = root / f"{name}-{stamp}-{suffix}"
    return candidate


RECORDERS = ("process", "inline")


def recording_sinks(out_dir: Path, *, background: bool = False) -> list[TraceSink]:
    """run.rrd and run.mcap sinks.

    background: write on worker threads. Right for a real-time loop that sleeps between ticks;
        wrong for an offline run, where a writer thread holding the GIL makes the loop wait for
        it after every ``mj_step`` (measured: 1.34 s against 1.15 s for the 150 s paper run).
    """
    from twin.recording.mcap_sink import McapSink
    from twin.recording.rerun_sink import RerunSink

    return [
        RerunSink(out_dir / "run.rrd", background=background),
        McapSink(out_dir / "run.mcap", background=background),
    ]


def run_sinks(out_dir: Path, record: bool, recorder: str = "process") -> list[TraceSink]:
    """The sinks of ``twin run``: trace.csv, and run.rrd and run.mcap when ``record``.

    recorder: ``"process"`` puts them all behind one ``RecorderProcess`` (a child process
        writes the files, the loop pays one pickle per block); ``"inline"`` writes them in the
        loop's thread, as the lab does with threads (``recording_sinks``).
    """
    if recorder == "process":
        specs = [SinkSpec("csv", out_dir / "trace.csv")]
        if record:
            specs += [SinkSpec("rerun", out_dir / "run.rrd"),
                      SinkSpec("mcap", out_dir / "run.mcap")]
        return [RecorderProcess(specs)]
    if recorder != "inline":
        raise ValueError(f"recorder = {recorder!r}: must be one of {', '.join(RECORDERS)}")
    sinks: list[TraceSink] = [CsvSink(out_dir / "trace.csv")]
    if record:
        sinks.extend(recording_sinks(out_dir))
    return sinks


def prepare_run_dir(scenario: Scenario, out: Path | None) -> Path:
    """Create the run folder and write the resolved scenario into it before anything runs."""
    out_dir = out if out is not None else default_run_dir(scenario.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "scenario.toml").write_text(tomli_w.dumps(scenario_to_dict(scenario)))
    return out_dir


def write_summary(out_dir: Path, summary: dict[str, Any]) -> Path:
    path = out_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    return path


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


def execute(
    scenario: Scenario,
    out_dir: Path,
    record: bool,
    plot: bool = False,
    recorder: str = "inline",
    engine: str = "auto",
) -> dict[str, Any]:
    """Run a scenario into ``out_dir``: trace.csv (+ run.rrd, run.mcap), summary.json (+ PNGs).

    recorder: see ``run_sinks``. ``twin run`` passes ``"process"``; the default stays
        ``"inline"`` for callers that already keep every core busy (a sweep's workers), where
        a recorder process per run would only add its start-up and imports (about 0.7 s of CPU).
    engine: see ``run_scenario``.
    """
    try:
        result = run_scenario(scenario, run_sinks(out_dir, record, recorder), engine)
    except RunInterrupted as interrupted:
        write_summary(out_dir, interrupted.result.summary)
        raise
    write_summary(out_dir, result.summary)
    if plot:
        from twin.recording.plots import plot_run

        plot_run(out_dir)
    return result.summary
