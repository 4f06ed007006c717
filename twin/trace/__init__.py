"""The run's trace: its columns and events, the writer that fills it, the summary and run info.

``columns`` (the trace, its columns, events, blocks, ``RunInfo`` and the ``TraceSink`` protocol
the recorders implement), ``writer`` (``TraceWriter``: fills the trace tick by tick, derives the
true-geometry columns and flag events per block, feeds the sinks), ``geometry`` (element-wise
range and bearing of logged poses), ``summary`` (``summarize``: summary.json), ``run``
(``RunResult``, ``run_info``). Shared by the offline loop and the real lab runner.

``columns`` is imported here; the rest on first use (PEP 562), so a recorder that needs only the
columns does not load the controller and the scenario design.
"""

from __future__ import annotations

from twin.lazy import lazy_attributes
from twin.trace.columns import (
    COLUMN_NAMES,
    COLUMNS,
    EVENT_KINDS,
    LAW_PREFIX,
    Column,
    Event,
    RunInfo,
    Trace,
    TraceBlock,
    TraceSink,
    law_column,
    trace_columns,
)

_LAZY = {
    "BLOCK_S": "writer",
    "LAB_BLOCK_S": "writer",
    "TraceWriter": "writer",
    "column_step": "writer",
    "frame_bearing": "geometry",
    "summarize": "summary",
    "RunResult": "run",
    "run_geometry": "run",
    "run_info": "run",
}
"""Public name -> its module, imported on first use (PEP 562)."""

__all__ = [
    *_LAZY, "COLUMNS", "COLUMN_NAMES", "Column", "EVENT_KINDS", "Event", "LAW_PREFIX",
    "RunInfo", "Trace", "TraceBlock", "TraceSink", "law_column", "trace_columns",
]


__getattr__ = lazy_attributes(__name__, _LAZY)
