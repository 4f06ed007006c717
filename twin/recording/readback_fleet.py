"""Read a fleet's run folder back (docs/fleet.md): each robot's trace.csv, fleet.csv, and
whether run.rrd and run.mcap hold every robot's rows.

A whole fleet recording holds, per robot, as many rows of ``world/robots/<name>/pose`` in
run.rrd and messages on ``/robots/<name>/metrics`` in run.mcap as its trace.csv has rows, and
as many ``/fleet/distances`` messages (and ``plots/robot_distance/min`` rows) as fleet.csv has
rows; anything else is named as a problem (the recording lost or gained rows).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from twin.recording.damage_fleet import fleet_names, is_fleet_folder
from twin.recording.fleet_csv import FLEET_CSV, read_fleet_csv, robot_trace_name
from twin.recording.readback_reports import RunReport, TraceReport


def read_fleet_trace(path: Path) -> TraceReport:
    """fleet.csv's rows and the time they cover [s]."""
    t = read_fleet_csv(path)["t_ns"] / 1e9
    return TraceReport(path, int(t.size), float(t[0]) if t.size else None,
                       float(t[-1]) if t.size else None)


def fleet_parts(run_dir: Path, attempt: Callable[[str, Callable[[Path], Any]], Any],
                ) -> tuple[dict[str, TraceReport | None], TraceReport | None]:
    """(each robot's trace report, fleet.csv's) of a fleet folder, read through ``attempt``
    (``readback.read_run``'s: an unreadable file becomes a problem); ({}, None) for one robot."""
    if not is_fleet_folder(run_dir):
        return {}, None
    from twin.recording.readback import read_trace

    robots = {name: attempt(robot_trace_name(name), read_trace) for name in fleet_names(run_dir)}
    return robots, attempt(FLEET_CSV, read_fleet_trace)


def fleet_recording_problems(report: RunReport) -> list[str]:
    """Per robot, run.rrd's pose rows and run.mcap's metrics messages against its trace.csv's
    rows; the distance rows against fleet.csv's."""
    problems: list[str] = []
    for name, trace in report.robots.items():
        if trace is not None:
            problems += rrd_count_problems(report, f"world/robots/{name}/pose", trace)
            problems += mcap_count_problems(report, f"/robots/{name}/metrics", trace)
    if report.fleet is not None:
        problems += rrd_count_problems(report, "plots/robot_distance/min", report.fleet)
        problems += mcap_count_problems(report, "/fleet/distances", report.fleet)
    return problems


def rrd_count_problems(report: RunReport, entity: str, trace: TraceReport) -> list[str]:
    """run.rrd's rows of ``entity`` (no leading slash) against ``trace``'s rows: [] when they
    agree or the folder has no run.rrd, else the problem."""
    if report.rrd is None:
        return []
    found = report.rrd.entities.get(f"/{entity}")
    rows = found.rows if found is not None else 0
    if rows == trace.rows:
        return []
    return [f"{report.rrd.path}: {rows} rows of {entity}, but {trace.path} has {trace.rows}"]


def mcap_count_problems(report: RunReport, topic: str, trace: TraceReport) -> list[str]:
    """run.mcap's messages on ``topic`` against ``trace``'s rows: [] when they agree or the
    folder has no run.mcap, else the problem."""
    if report.mcap is None:
        return []
    channel = report.mcap.channels.get(topic)
    messages = channel.messages if channel is not None else 0
    if messages == trace.rows:
        return []
    return [f"{report.mcap.path}: {messages} messages on {topic}, but {trace.path} has "
            f"{trace.rows} rows"]
