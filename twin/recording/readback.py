"""Read a run folder back from its files: run.rrd, run.mcap, summary.json, trace.csv.

Nothing here trusts memory: every figure comes from the files, with the official readers
(``rerun.chunk.RrdReader`` and the ``mcap`` stream reader, ``mcap_protobuf`` decoders built from
the schemas embedded in the file). A recording whose writer was killed is read up to its last
complete record and reported as ``truncated``:

- .rrd without footer: ``RrdReader.stream()`` still reads every flushed chunk; a file cut inside
  a frame is first repaired into a temporary copy with ``rerun rrd merge --continue-on-error``.
- .mcap without summary/footer: read record by record until the stream breaks off.

The readers are in ``readback_rrd`` and ``readback_mcap``, the reports in ``readback_reports``;
this module reads a whole run folder and names the public API.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import tomllib

from twin.errors import RecordingError
from twin.recording.readback_mcap import iter_mcap_messages, mcap_metrics, read_mcap
from twin.recording.readback_reports import (
    MCAP_NAME,
    RRD_NAME,
    SCENARIO_NAME,
    SUMMARY_NAME,
    TIMELINE,
    TRACE_NAME,
    ChannelInfo,
    EntityInfo,
    McapReport,
    RecordedEvent,
    RrdReport,
    RunReport,
    TraceReport,
)
from twin.recording.readback_rrd import read_rrd, rerun_executable, rrd_columns, rrd_series

__all__ = [
    "MCAP_NAME", "RRD_NAME", "SCENARIO_NAME", "SUMMARY_NAME", "TIMELINE", "TRACE_NAME",
    "ChannelInfo", "EntityInfo", "McapReport", "RecordedEvent", "RrdReport", "RunReport",
    "TraceReport", "iter_mcap_messages", "mcap_metrics", "read_mcap", "read_rrd", "read_run",
    "read_trace", "rerun_executable", "rrd_columns", "rrd_series",
]  # fmt: skip


def _read_json(path: Path) -> Mapping[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise RecordingError(f"{path}: {error}") from None


def _read_toml(path: Path) -> Mapping[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise RecordingError(f"{path}: {error}") from None


def read_trace(path: Path) -> TraceReport:
    from twin.recording.csv_sink import read_trace_csv

    t = read_trace_csv(path)["t_s"]
    return TraceReport(path, int(t.size), float(t[0]) if t.size else None,
                       float(t[-1]) if t.size else None)


def read_run(run_dir: str | Path) -> RunReport:
    """Read every file of a run folder that exists; unreadable ones are listed in ``problems``."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RecordingError(f"{run_dir}: not a run folder (no such directory)")
    problems: list[str] = []

    def attempt(name: str, reader: Callable[[Path], Any]) -> Any:
        path = run_dir / name
        if not path.exists():
            return None
        try:
            return reader(path)
        except RecordingError as error:
            problems.append(str(error))
        except Exception as error:  # a broken file must not hide the others
            problems.append(f"{path}: {type(error).__name__}: {error}")
        return None

    from twin.recording.readback_fleet import fleet_parts

    robots, fleet = fleet_parts(run_dir, attempt)
    report = RunReport(
        run_dir=run_dir,
        summary=attempt(SUMMARY_NAME, _read_json),
        scenario=attempt(SCENARIO_NAME, _read_toml),
        trace=attempt(TRACE_NAME, read_trace),
        rrd=attempt(RRD_NAME, read_rrd),
        mcap=attempt(MCAP_NAME, read_mcap),
        problems=tuple(problems),
        robots=robots,
        fleet=fleet,
    )
    if robots:
        from twin.recording.readback_fleet import fleet_recording_problems

        report = dataclasses.replace(
            report, problems=(*report.problems, *fleet_recording_problems(report)))
    return _unfinished(report)


def _unfinished(report: RunReport) -> RunReport:
    """A run whose recordings are complete but which has no summary.json did not finish: the
    recorder process closed them after the run process died. Say so (with their last error
    event) as a problem, since every file on its own reads as complete."""
    recordings = [r for r in (report.mcap, report.rrd) if r is not None and not r.truncated]
    if report.summary is not None or not recordings or (report.run_dir / SUMMARY_NAME).exists():
        return report
    last = next((r.events[-1] for r in recordings if r.events), None)
    ending = f"; the recordings end with: {last.message}" if last and last.kind == "error" else ""
    problem = f"{report.run_dir / SUMMARY_NAME}: missing, the run did not finish{ending}"
    return dataclasses.replace(report, problems=(*report.problems, problem))
