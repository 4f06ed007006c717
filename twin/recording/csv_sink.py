"""``trace.csv``: the trace as CSV, written block by block and flushed, and read back.

One header line with the column names of ``trace.COLUMNS`` followed by the law's diagnostic
columns ``law_<name>`` (``RunInfo.law_columns``); floats with 17 significant digits (round-trip
exact), booleans as 0/1, NaN as ``nan``.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import RecordingError
from twin.recording import BlockOutlet
from twin.trace.columns import COLUMN_NAMES, COLUMNS, LAW_PREFIX, RunInfo, TraceBlock, trace_columns

_FORMATS = {"int64": "%d", "float64": "%.17g", "bool": "%d"}


class CsvSink:
    """Streams the trace to ``path`` (a TraceSink).

    background: format and write each block on a worker thread (``recording.BlockWorker``, one
        block in flight); for real-time loops with idle time between ticks. Offline, the writer
        thread holding the GIL delays the loop after every ``mj_step``, so the default is off.
    """

    def __init__(self, path: str | Path, *, background: bool = False) -> None:
        self.path = Path(path)
        self._file: io.TextIOBase | None = None
        self._columns = COLUMNS
        self._fmt = ",".join(_FORMATS[c.dtype] for c in COLUMNS)
        self._background = background
        self._outlet: BlockOutlet | None = None

    def open(self, info: RunInfo) -> None:
        self._columns = trace_columns(tuple(info.law_columns))
        self._fmt = ",".join(_FORMATS[c.dtype] for c in self._columns)
        self._file = self.path.open("w", encoding="utf-8", newline="\n")
        self._file.write(",".join(c.name for c in self._columns) + "\n")
        self._file.flush()
        self._outlet = BlockOutlet(self._write_block, self._background, f"csv-{self.path.name}")

    def write(self, block: TraceBlock) -> None:
        if self._file is None or self._outlet is None or block.stop <= block.start:
            return
        self._outlet.put(block)

    def _write_block(self, block: TraceBlock) -> None:
        table = np.column_stack(
            [block.columns[c.name].astype(np.float64) for c in self._columns]
        )
        buffer = io.StringIO()
        np.savetxt(buffer, table, fmt=self._fmt, delimiter=",")
        self._file.write(buffer.getvalue())
        self._file.flush()

    def close(self, summary: Mapping[str, Any] | None) -> None:
        try:
            if self._outlet is not None:
                self._outlet.finish()
        finally:
            self._outlet = None
            if self._file is not None:
                self._file.close()
                self._file = None


def read_csv_lines(path: Path) -> tuple[list[str], list[str]]:
    """The header fields of a CSV file written here and all its lines (the header's first);
    a file that cannot be read raises ``RecordingError`` naming it."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as error:
        raise RecordingError(f"{path}: cannot read: {error.strerror or error}") from None
    return (lines[0].split(",") if lines else []), lines


def read_trace_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a ``trace.csv`` with the dtypes of ``trace.COLUMNS``, then its law columns
    ``law_<name>`` as float64 (a partial last line is dropped, as after a crash)."""
    path = Path(path)
    header, lines = read_csv_lines(path)
    law = header[len(COLUMN_NAMES):]
    if header[: len(COLUMN_NAMES)] != list(COLUMN_NAMES) or not all(
        name.startswith(LAW_PREFIX) and len(name) > len(LAW_PREFIX) for name in law
    ):
        raise RecordingError(f"{path}: header does not match the trace columns")
    columns = trace_columns(tuple(name[len(LAW_PREFIX):] for name in law))
    rows = [line for line in lines[1:] if line.count(",") == len(columns) - 1]
    if not rows:
        return {c.name: np.zeros(0, dtype=c.dtype) for c in columns}
    table = np.loadtxt(io.StringIO("\n".join(rows)), delimiter=",", ndmin=2, dtype=np.float64)
    out: dict[str, np.ndarray] = {}
    for i, c in enumerate(columns):
        if c.dtype == "int64":
            out[c.name] = np.array([int(row.split(",", i + 1)[i]) for row in rows], dtype=np.int64)
        else:
            out[c.name] = table[:, i].astype(c.dtype)
    return out
