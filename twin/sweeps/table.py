"""The sweep's results table ``results.csv``: one row per run, appended as runs finish.

Consistency rules:

- Each finished run is appended as one complete line with a single ``os.write`` on an ``O_APPEND``
  descriptor, so an interrupt (Ctrl-C, a kill) leaves whole lines; a torn last line (no newline)
  is dropped when the table is reopened.
- ``finish()`` rewrites the table sorted by run index (temporary file, then ``os.replace``), so the
  same sweep gives byte-identical files whatever the order in which runs finished.
- ``--resume`` reopens the table, checks that every row belongs to this sweep (run index, derived
  seed and swept values), and the runs already in it are skipped.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from twin.errors import SweepError
from twin.sweeps.fleet_rows import FLEET_COLUMNS
from twin.sweeps.model import RunSpec, SweepSpec, toml_value

HEAD_COLUMNS = ("run", "seed")
VERDICT_COLUMNS = (
    "status",             # "ok", "error" (the run reported an error), "failed" (it raised)
    "error",              # one line; empty when status is "ok"
    "certified",          # the design certificate of the run's scenario
    "certificate_reasons",  # its reasons, joined by "; "
    "in_theta",           # r0 >= r_a, 0 < theta0 < pi and eta(r0, theta0) < delta
    "eta0",               # eta(r0, theta0) [-]
    "guaranteed_min_range_m",  # the certificate's lower bound on r, r_a (1 + phi(r_a) - eta0) [m]
    "kappa_threshold",    # k V delta^2 exp(-2 W(0)) [1/s], empty when undefined
    "kappa_ratio",        # kappa / kappa_threshold [-]: >= 1, Theorem 6: at most one entry into C_a
    "single_entry_proven",  # kappa >= k V delta^2: at most one entry, as the proof supports
    "initial_range_m",    # r0 [m]
    "initial_bearing_rad",  # theta0 in [0, 2 pi) [rad]
)
SUMMARY_COLUMNS = (
    "scenario",
    "duration_s",
    "ticks",
    "min_range_m",
    "min_hull_range_m",
    "safe",
    "safety_breaches",
    "aux_entries",
    "final_range_m",
    "final_bearing_deg",
    "final_turn_rate_radps",
    "converged",
    "converged_at_s",
    "max_wheel_speed_mps",
    "max_wheel_cmd_mps",
    "saturated_fraction",
    "barrier_breaches",
    "stale_frames",
    "mocap_frames_lost",
    "watchdog_stops",
    "loop_period_mean_s",
    "loop_period_std_s",
    "loop_period_max_s",
    "expectations_ok",
    "range_error_rms_m",
    "range_rate_error_rms_mps",
)
"""Summary fields of ``twin run`` in the table (``expectations_ok``: every expectation held)."""
TEXT_COLUMNS = frozenset({"status", "error", "certificate_reasons", "scenario", "closest_pair"})
STATUSES = ("ok", "error", "failed")


def columns_for(spec: SweepSpec) -> tuple[str, ...]:
    """The table's header: run, seed, every swept key by its dotted name, verdict, summary, and
    for a fleet sweep (``is_fleet_sweep``) the fleet's columns (``fleet_rows.FLEET_COLUMNS``)."""
    fleet = FLEET_COLUMNS if is_fleet_sweep(spec) else ()
    return (*HEAD_COLUMNS, *spec.swept_keys, *VERDICT_COLUMNS, *SUMMARY_COLUMNS, *fleet)


def is_fleet_sweep(spec: SweepSpec) -> bool:
    """The sweep runs several robots: its base has ``[[robots]]`` or ``[fleet] count``, or the
    sweep sets or sweeps ``fleet.count`` (a single-robot sweep's table keeps its columns)."""
    from twin.scenario import read_toml

    base = read_toml(spec.base)
    fleet = base.get("fleet")
    keys = {k for k, _ in spec.fixed} | set(spec.swept_keys)
    return ("robots" in base or (isinstance(fleet, dict) and "count" in fleet)
            or "fleet.count" in keys)


def format_cell(value: Any) -> str:
    """A value as a CSV cell: '' for None, true/false, repr for floats (exact round trip)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return " | ".join(value.splitlines())
    if isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
        return "; ".join(value)
    return toml_value(value)


def parse_cell(column: str, text: str) -> Any:
    """Inverse of ``format_cell`` for reading a table back (text columns stay strings)."""
    if column in TEXT_COLUMNS:
        return text
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


class ResultsTable:
    """An append-only CSV table of run rows, keyed by run index.

    Use ``ResultsTable.open(path, columns, resume=...)``; ``append`` each finished row; ``finish``
    once at the end (also after an interrupt).
    """

    def __init__(self, path: Path, columns: Sequence[str], rows: dict[int, dict[str, Any]]) -> None:
        self.path = path
        self.columns = tuple(columns)
        self._rows = rows
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    @classmethod
    def open(cls, path: str | Path, columns: Sequence[str], *, resume: bool) -> ResultsTable:
        """Create the table, or reopen it with ``resume``; ``SweepError`` if that is not allowed."""
        path = Path(path)
        exists = path.exists() and path.stat().st_size > 0
        if exists and not resume:
            rule = "already holds results.csv: pass --resume to continue it, or another --out"
            raise SweepError("--out", str(path.parent), rule)
        rows = _read(path, columns) if exists else {}
        if not path.exists() or path.stat().st_size == 0:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(_line(columns), encoding="utf-8")
        return cls(path, columns, rows)

    @property
    def done(self) -> frozenset[int]:
        """Run indices already in the table."""
        return frozenset(self._rows)

    def rows(self) -> list[dict[str, Any]]:
        """Every row, sorted by run index (values typed as ``parse_cell`` reads them)."""
        return [self._rows[i] for i in sorted(self._rows)]

    def append(self, row: Mapping[str, Any]) -> None:
        """Write one finished run as one line; a run already in the table is ignored."""
        index = int(row["run"])
        if index in self._rows:
            return
        cells = [format_cell(row.get(c)) for c in self.columns]
        os.write(self._fd, _line(cells).encode("utf-8"))
        self._rows[index] = _typed_row(self.columns, cells)

    def finish(self) -> None:
        """Rewrite the table sorted by run index (atomically) and close it."""
        if self._fd < 0:
            return
        os.close(self._fd)
        self._fd = -1
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w", encoding="utf-8", newline="") as handle:
            handle.write(_line(self.columns))
            for row in self.rows():
                handle.write(_line([format_cell(row.get(c)) for c in self.columns]))
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, self.path)

    def verify(self, runs: Sequence[RunSpec]) -> None:
        """Check that every row is a run of this sweep: same index range, seed and swept values."""
        by_index = {run.index: run for run in runs}
        for index, row in self._rows.items():
            run = by_index.get(index)
            if run is None:
                self._mismatch(index, "run", index, f"is not in this sweep's 0..{len(runs) - 1}")
            if row["seed"] != run.seed:
                self._mismatch(index, "seed", row["seed"], f"this sweep derives {run.seed}")
            for key, value in run.swept:
                if format_cell(row[key]) != format_cell(value):
                    self._mismatch(index, key, row[key], f"this sweep sets {format_cell(value)}")

    def _mismatch(self, index: int, column: str, value: Any, rule: str) -> None:
        rule = f"{rule}: the table belongs to another sweep"
        raise SweepError(f"results.csv run {index} {column}", value, rule)


def _typed_row(columns: Sequence[str], cells: Sequence[str]) -> dict[str, Any]:
    return {c: parse_cell(c, cell) for c, cell in zip(columns, cells, strict=True)}


def _line(cells: Iterable[str]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(list(cells))
    return buffer.getvalue()


def _read(path: Path, columns: Sequence[str]) -> dict[int, dict[str, Any]]:
    """Read a table, dropping a torn last line (and truncating it from the file)."""
    data = path.read_bytes()
    if not data.endswith(b"\n"):
        data = data[: data.rfind(b"\n") + 1]
        with open(path, "r+b") as handle:
            handle.truncate(len(data))
    reader = csv.reader(io.StringIO(data.decode("utf-8"), newline=""))
    header = next(reader, None)
    if header is None:
        return {}
    if tuple(header) != tuple(columns):
        rule = f"header differs from this sweep's columns {list(columns)}: another sweep"
        raise SweepError("results.csv header", header, rule)
    rows: dict[int, dict[str, Any]] = {}
    for number, cells in enumerate(reader, start=2):
        if len(cells) != len(columns):
            raise SweepError(f"results.csv line {number}", cells, f"needs {len(columns)} cells")
        row = _typed_row(columns, cells)
        if not isinstance(row["run"], int) or row["status"] not in STATUSES:
            raise SweepError(f"results.csv line {number}", cells, "is not a run row")
        rows.setdefault(row["run"], row)
    return rows


def is_failed(row: Mapping[str, Any]) -> bool:
    """The run did not finish with status ``ok`` (it raised, or reported an error)."""
    return row.get("status") != "ok"


def is_breach(row: Mapping[str, Any]) -> bool:
    """The run finished and was not safe: its closest approach fell below r_s."""
    return row.get("status") == "ok" and row.get("safe") is False


def is_number(value: Any) -> bool:
    """A finite int or float (not bool): a usable table value."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
