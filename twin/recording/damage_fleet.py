"""What is wrong with a fleet's run folder (docs/fleet.md, "Run folder"), from its files alone.

A fleet's folder holds ``fleet.csv`` or ``robots/`` (or a summary with a ``fleet`` table). Its
robots are the summary's ``fleet.robots`` (else the folders under ``robots/``). Checked:

- missing: scenario.toml, summary.json, fleet.csv, any robot's ``robots/<name>/trace.csv``, or
  one recording without the other;
- summary.json as a run's (``damage.summary_ticks``), and ``robots`` a table per robot;
- each robot's trace.csv as one robot's (``damage.trace_damage``, its law columns allowed)
  against its own summary's ``ticks`` and ``min_range_m``;
- fleet.csv: the header ``fleet_csv.fleet_columns`` of the robots, every row with that many
  numbers, the last row whole, ``t_ns`` strictly increasing, and no ``min_distance_m`` below
  the summary's ``fleet.min_robot_distance_m``;
- run.rrd, run.mcap and the marker's checksums as one robot's folder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from twin.recording.fleet_csv import FLEET_CSV, ROBOTS_DIR, fleet_columns, robot_trace_name

MIN_DISTANCE_TOL_M = 1e-9
"""Round-off allowed between fleet.csv's distances and the summary's [m]."""


def _summary(run_dir: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def is_fleet_folder(run_dir: Path) -> bool:
    """Whether ``run_dir`` is a fleet's: fleet.csv, a summary with ``fleet``, or robots/ without
    a trace.csv (a one-robot folder that holds a folder named robots stays one robot's)."""
    if (run_dir / FLEET_CSV).exists():
        return True
    if (run_dir / ROBOTS_DIR).is_dir() and not (run_dir / "trace.csv").exists():
        return True
    summary = _summary(run_dir)
    return summary is not None and isinstance(summary.get("fleet"), dict)


def fleet_names(run_dir: Path) -> tuple[str, ...]:
    """The robots of a fleet folder: the summary's ``fleet.robots``, else the folders under
    robots/ in name order."""
    summary = _summary(run_dir) or {}
    names = (summary.get("fleet") or {}).get("robots") if isinstance(
        summary.get("fleet"), dict) else None
    if isinstance(names, list) and names and all(isinstance(n, str) for n in names):
        return tuple(names)
    folder = run_dir / ROBOTS_DIR
    return tuple(sorted(p.name for p in folder.iterdir() if p.is_dir())) if folder.is_dir() else ()


def _number(value: Any) -> float | None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    return float(value) if ok and math.isfinite(value) else None


def robot_summaries(run_dir: Path) -> dict[str, dict[str, Any]]:
    """The summary's ``robots`` table (name -> that robot's summary), {} when absent."""
    robots = (_summary(run_dir) or {}).get("robots")
    return {k: v for k, v in robots.items() if isinstance(v, dict)} if isinstance(
        robots, dict) else {}


def fleet_damage(run_dir: Path) -> list[str]:
    """Every problem of a fleet folder (empty: nothing is wrong); see the module docstring."""
    from twin.recording.damage import checksum_damage, recording_damage, summary_ticks

    problems = [f"{run_dir / n}: missing" for n in ("scenario.toml", "summary.json")
                if not (run_dir / n).exists()]
    _ticks, problem = summary_ticks(run_dir / "summary.json")
    problems += [problem] if problem else []
    names = fleet_names(run_dir)
    if not names:
        problems.append(f"{run_dir / ROBOTS_DIR}: no robots (summary.json names none, no "
                        "robots/<name>/ folder)")
    summaries = robot_summaries(run_dir)
    if (run_dir / "summary.json").exists() and problem is None and not summaries:
        problems.append(f"{run_dir / 'summary.json'}: no 'robots' table: not a fleet summary")
    for name in names:
        problems += robot_trace_damage(run_dir, name, summaries.get(name, {}))
    fleet_csv = run_dir / FLEET_CSV
    if not fleet_csv.exists():
        problems.append(f"{fleet_csv}: missing")
    elif names:
        fleet = (_summary(run_dir) or {}).get("fleet") or {}
        problems += fleet_csv_damage(fleet_csv, names,
                                     _number(fleet.get("min_robot_distance_m")))
    problems += recording_damage(run_dir)
    return problems + checksum_damage(run_dir, problems)


def robot_trace_damage(run_dir: Path, name: str, summary: dict[str, Any]) -> list[str]:
    """One robot's trace.csv against its own summary (``ticks``, ``min_range_m``)."""
    from twin.recording.damage import trace_damage

    path = run_dir / robot_trace_name(name)
    if not path.exists():
        return [f"{path}: missing"]
    ticks = summary.get("ticks")
    ticks = ticks if isinstance(ticks, int) and not isinstance(ticks, bool) else None
    return trace_damage(path, ticks, _number(summary.get("min_range_m")), law_columns=True)


def fleet_csv_damage(path: Path, names: tuple[str, ...],
                     min_distance_m: float | None = None) -> list[str]:
    """Header, field counts, numbers, a cut last row, time increasing, and the smallest
    ``min_distance_m`` against the summary's ``min_distance_m``."""
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as error:
        return [f"{path}: cannot read as UTF-8 text: {error}"]
    lines = text.split("\n")
    expected = list(fleet_columns(names))
    if lines[0].split(",") != expected:
        return [f"{path}: the header is not {','.join(expected)}"]
    problems = []
    if not text.endswith("\n"):
        problems.append(f"{path}: the last row is cut off (no newline after line {len(lines)})")
    previous, closest = None, math.inf
    for number, line in enumerate(lines[1:-1], start=2):
        fields = line.split(",")
        try:
            values = [float(f) for f in fields]
        except ValueError:
            return [*problems, f"{path}: line {number} holds a field that is not a number"]
        if len(values) != len(expected):
            return [*problems, f"{path}: line {number} has {len(values)} fields, not "
                               f"{len(expected)}"]
        if previous is not None and not values[0] > previous:
            return [*problems, f"{path}: line {number}: t_ns = {fields[0]} does not exceed the "
                               "line before's: the time must strictly increase"]
        previous = values[0]
        if math.isfinite(values[2]):
            closest = min(closest, values[2])
    if min_distance_m is not None and closest < min_distance_m - MIN_DISTANCE_TOL_M:
        problems.append(f"{path}: its smallest min_distance_m {closest!r} m is below "
                        f"summary.json's fleet.min_robot_distance_m = {min_distance_m!r} m: "
                        "they disagree")
    return problems
