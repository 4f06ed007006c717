"""A fleet's CSV files (docs/fleet.md, "Run folder"): ``robots/<name>/trace.csv`` per robot, as
one robot's ``trace.csv`` (``CsvSink`` as is), and ``fleet.csv``, the robot-to-robot distances.

``fleet.csv``: one header line ``t_ns,t_s,min_distance_m,distance_<a>__<b>_m...`` (the pair
block's columns, ``PAIR_COLUMNS`` and ``pair_column(a, b)`` for every pair a < b in the fleet's
order), then one row per MoCap capture instant; ``t_ns`` an integer [ns], the distances [m] with
17 significant digits, NaN as ``nan``. Written block by block and flushed.
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import RecordingError
from twin.recording.csv_sink import CsvSink, read_csv_lines
from twin.trace.columns import PAIR_COLUMNS, PAIRS, Event, RunInfo, TraceBlock, pair_column

FLEET_CSV = "fleet.csv"
ROBOTS_DIR = "robots"
TRACE_CSV = "trace.csv"


def robot_trace_name(name: str) -> str:
    """The folder-relative path of robot ``name``'s trace: ``robots/<name>/trace.csv``."""
    return f"{ROBOTS_DIR}/{name}/{TRACE_CSV}"


def pair_names(robots: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """Every pair (a, b) of ``robots`` with a before b, in file order."""
    return tuple((a, b) for i, a in enumerate(robots) for b in robots[i + 1:])


def fleet_columns(robots: Sequence[str]) -> tuple[str, ...]:
    """The columns of fleet.csv (and of a pair block) for these robots."""
    return PAIR_COLUMNS + tuple(pair_column(a, b) for a, b in pair_names(robots))


def robot_info(info: RunInfo, name: str) -> RunInfo:
    """The RunInfo one robot's sinks get: its own law columns, no fleet."""
    return dataclasses.replace(info, law_columns=tuple(info.robot_law_columns.get(name, ())),
                               robots=(), robot_law_columns={})


def fleet_event(event: Event, robot: str) -> Event:
    """The event with its robot's name leading the message (``khepera_a: entered C_a ...``)."""
    if not robot or robot == PAIRS:
        return event
    return dataclasses.replace(event, message=f"{robot}: {event.message}")


class UnknownRobotError(RecordingError):
    """A block names a robot the fleet does not have."""

    def __init__(self, robot: str, robots: Sequence[str]) -> None:
        super().__init__(f"block.robot = {robot!r}: not a robot of this fleet "
                         f"({', '.join(robots)})")
        self.robot = robot


class FleetCsvSink:
    """``robots/<name>/trace.csv`` per robot and ``fleet.csv`` under ``run_dir`` (a TraceSink).

    Each robot's blocks go to its own ``CsvSink``; the pair blocks (``block.robot == PAIRS``)
    to fleet.csv; a block of no robot ("", the recorder child's last block) carries only events,
    which CSV does not hold.
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self._robots: dict[str, CsvSink] = {}
        self._pairs: io.TextIOBase | None = None
        self._columns: tuple[str, ...] = PAIR_COLUMNS

    def open(self, info: RunInfo) -> None:
        for name in info.robots:
            path = self.run_dir / robot_trace_name(name)
            path.parent.mkdir(parents=True, exist_ok=True)
            sink = CsvSink(path)
            sink.open(robot_info(info, name))
            self._robots[name] = sink
        self._columns = fleet_columns(info.robots)
        self._pairs = (self.run_dir / FLEET_CSV).open("w", encoding="utf-8", newline="\n")
        self._pairs.write(",".join(self._columns) + "\n")
        self._pairs.flush()

    def write(self, block: TraceBlock) -> None:
        if block.robot == PAIRS:
            self._write_pairs(block)
        elif block.robot in self._robots:
            self._robots[block.robot].write(block)
        elif block.robot or block.stop > block.start:
            raise UnknownRobotError(block.robot, tuple(self._robots))

    def _write_pairs(self, block: TraceBlock) -> None:
        if self._pairs is None or block.stop <= block.start:
            return
        t_ns = np.asarray(block.columns["t_ns"], dtype=np.int64)
        rest = np.column_stack([np.asarray(block.columns[c], dtype=np.float64)
                                for c in self._columns[1:]])
        buffer = io.StringIO()
        for t, row in zip(t_ns.tolist(), rest, strict=True):
            buffer.write(f"{t}," + ",".join(f"{v:.17g}" for v in row.tolist()) + "\n")
        self._pairs.write(buffer.getvalue())
        self._pairs.flush()

    def close(self, summary: Mapping[str, Any] | None) -> None:
        try:
            for sink in self._robots.values():
                sink.close(summary)
        finally:
            if self._pairs is not None:
                self._pairs.close()
                self._pairs = None


def read_fleet_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a ``fleet.csv``: ``t_ns`` int64, the others float64 (a partial last line is
    dropped, as after a crash)."""
    path = Path(path)
    header, lines = read_csv_lines(path)
    if tuple(header[:len(PAIR_COLUMNS)]) != PAIR_COLUMNS:
        raise RecordingError(f"{path}: header does not start with {','.join(PAIR_COLUMNS)}")
    rows = [line.split(",") for line in lines[1:] if line.count(",") == len(header) - 1]
    out: dict[str, np.ndarray] = {"t_ns": np.array([int(r[0]) for r in rows], dtype=np.int64)}
    for i, name in enumerate(header[1:], start=1):
        out[name] = np.array([float(r[i]) for r in rows], dtype=np.float64)
    return out
