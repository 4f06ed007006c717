"""A sweep executor on the batched path: runs in chunks of many worlds, rows as ``execute_run``'s.

``BatchedExecutor`` has the ``map_unordered(runs, fn)`` of ``sweep.execute``'s executors. For
``fn = execute_run`` (recording off) it loads a chunk of runs, simulates them with ``run_batch``
and yields every row exactly as ``execute_run`` builds it (certificate and summary columns,
``failed`` rows for runs that do not load); traces are dropped after each chunk, so memory stays
that of one chunk. For any other ``fn`` (e.g. recording runs) it falls back to this process, one
run at a time.

``prefer_batched`` is the rule ``twin sweep`` can use to pick it: recording off, no Dask
scheduler, and enough runs for the batch to beat a process per core. How many depends on the
loop those processes would run: the Python loop loses from 8 runs on, while the compiled loop
(``compiled_loop``) is within about 15 % of bare batched stepping itself, so the batch (a lane
per core, ``batch._run_lanes``) only pulls ahead from about 64 runs (2 cores, paper runs of
150 s with lab noise: 16 runs 0.78x, 32 runs 0.87x, 64 runs 1.03-1.06x the 2-process rate).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from khepera_twin.batch import MAX_WORLDS, run_batch
from khepera_twin.sweep.execute import (
    RunFunction,
    SerialExecutor,
    available_cores,
    base_row,
    describe,
    execute_run,
    prepare_row,
    summary_fields,
)
from khepera_twin.sweep.spec import RunSpec

Row = dict[str, Any]

CHUNK_RUNS = 128
"""Runs per chunk: rows arrive every chunk (progress), memory is one chunk's (~5 MB per 150 s
run), and the per-block Python work is shared by this many worlds."""
MIN_RUNS = 8
"""From about this many runs a batch on 2 threads beats 2 processes running the Python loop
(measured against twice the one-process rate: 4 runs 0.8x, 8 runs 1.0x, 16 runs 1.2x, 64 runs
1.3x)."""
MIN_RUNS_COMPILED = 64
"""The same against 2 processes running the compiled loop (see the module docstring)."""


def prefer_batched(
    run_count: int, record: bool, scheduler: str | None = None, compiled: bool = False
) -> bool:
    """Whether ``twin sweep`` should use ``BatchedExecutor`` (see the module docstring);
    ``compiled``: every run would run on the compiled loop in a worker process."""
    enough = run_count >= (MIN_RUNS_COMPILED if compiled else MIN_RUNS)
    return not record and not scheduler and enough


@dataclass
class BatchedExecutor:
    """Runs in chunks of ``chunk`` worlds stepped by ``mujoco.batch`` on ``nthread`` threads."""

    nthread: int = 0
    chunk: int = CHUNK_RUNS
    name: str = "batched"
    workers: int = field(init=False)
    """The threads stepping the worlds (``nthread``, or every core this process may use)."""

    def __post_init__(self) -> None:
        self.workers = self.nthread or available_cores()

    def map_unordered(self, runs: Sequence[RunSpec], fn: RunFunction) -> Iterator[Row]:
        if fn is not execute_run:
            yield from SerialExecutor().map_unordered(runs, fn)
            return
        for first in range(0, len(runs), self.chunk):
            yield from batch_rows(runs[first : first + self.chunk], self.nthread)


def batch_rows(runs: Sequence[RunSpec], nthread: int = 0) -> list[Row]:
    """The rows ``execute_run`` would give for ``runs``, simulated together (input order)."""
    rows: list[Row] = []
    loaded: list[tuple[Row, Any]] = []
    for run in runs:
        row = base_row(run)
        try:
            loaded.append((row, prepare_row(row, run)))
        except Exception as error:  # as execute_run: a run that raises is a failed row
            row["status"], row["error"] = "failed", describe(error)
        rows.append(row)
    results = run_batch([s for _, s in loaded], nthread=nthread, max_worlds=MAX_WORLDS)
    for (row, _), result in zip(loaded, results, strict=True):
        row.update(summary_fields(result.summary))
    return rows
