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
    problems = []
    for name, trace in report.robots.items():
        if trace is None:
            continue
        if report.rrd is not None:
            entity = report.rrd.entities.get(f"/world/robots/{name}/pose")
            rows = entity.rows if entity is not None else 0
            if rows != trace.rows:
                problems.append(f"{report.rrd.path}: {rows} rows of world/robots/{name}/pose, "
                                f"but {trace.path} has {trace.rows}")
        if report.mcap is not None:
            channel = report.mcap.channels.get(f"/robots/{name}/metrics")
            messages = channel.messages if channel is not None else 0
            if messages != trace.rows:
                problems.append(f"{report.mcap.path}: {messages} messages on /robots/{name}/"
                                f"metrics, but {trace.path} has {trace.rows} rows")
    if report.fleet is not None and report.rrd is not None:
        entity = report.rrd.entities.get("/plots/robot_distance/min")
        rows = entity.rows if entity is not None else 0
        if rows != report.fleet.rows:
            problems.append(f"{report.rrd.path}: {rows} rows of plots/robot_distance/min, but "
                            f"{report.fleet.path} has {report.fleet.rows}")
    if report.fleet is not None and report.mcap is not None:
        channel = report.mcap.channels.get("/fleet/distances")
        messages = channel.messages if channel is not None else 0
        if messages != report.fleet.rows:
            problems.append(f"{report.mcap.path}: {messages} messages on /fleet/distances, "
                            f"but {report.fleet.path} has {report.fleet.rows} rows")
    return problems
