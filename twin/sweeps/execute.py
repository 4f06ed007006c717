"""Running a sweep: ``run_sweep`` drives an executor over the runs into a ``ResultsTable``.

Rows are deterministic: a row depends only on its ``RunSpec`` (the run's scenario and derived seed),
never on which process ran it, so every executor and worker count gives the same table. The run
function is in ``runs``, the executors in ``executors``; their public names are re-exported here.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from twin.errors import SweepInterruptedError, WorkerLostError
from twin.sweeps.executors import (
    DaskExecutor,
    Executor,
    ProcessExecutor,
    SerialExecutor,
    available_cores,
    make_executor,
    worker_init,
)
from twin.sweeps.model import RunSpec
from twin.sweeps.runs import (
    Row,
    RunFunction,
    base_row,
    certificate_fields,
    describe,
    execute_run,
    guarded,
    prepare_row,
    summary_fields,
)
from twin.sweeps.table import ResultsTable, is_breach, is_failed

__all__ = [
    "DaskExecutor", "Executor", "ProcessExecutor", "Row", "RunFunction", "SerialExecutor",
    "SweepInterruptedError", "SweepProgress", "WorkerLostError", "available_cores", "base_row",
    "certificate_fields", "describe", "execute_run", "execution_record", "guarded",
    "make_executor", "prepare_row", "run_sweep", "summary_fields", "worker_init",
]


@dataclass(frozen=True)
class SweepProgress:
    """What a progress callback sees after each row: runs done (of total), failed and breached
    so far (resumed rows included), and the time since this session started [s]."""

    done: int
    total: int
    failed: int
    breached: int
    elapsed_s: float


def run_sweep(
    runs: Sequence[RunSpec],
    table: ResultsTable,
    executor: Executor,
    fn: RunFunction = execute_run,
    on_row: Callable[[Row, SweepProgress], None] | None = None,
) -> float:
    """Run every run not yet in ``table``; append each row as it arrives; return wall time [s].

    On Ctrl-C (or any error) the table is still finished (sorted, whole lines), then
    ``SweepInterruptedError`` (or the error) is raised.
    """
    pending = [run for run in runs if run.index not in table.done]
    start = time.perf_counter()
    previous = table.rows()
    failed = sum(is_failed(r) for r in previous)
    breached = sum(is_breach(r) for r in previous)
    done = len(runs) - len(pending)
    try:
        for row in executor.map_unordered(pending, fn):
            table.append(row)
            done += 1
            failed += is_failed(row)
            breached += is_breach(row)
            if on_row is not None:
                elapsed = time.perf_counter() - start
                on_row(row, SweepProgress(done, len(runs), failed, breached, elapsed))
    except KeyboardInterrupt:
        raise SweepInterruptedError(f"interrupted after {done} of {len(runs)} runs") from None
    finally:
        table.finish()
    return time.perf_counter() - start


def execution_record(executor: Executor, runs_before: int, runs_now: int,
                     wall_s: float | None) -> dict[str, object]:
    """What ``sweep.json`` says of how the sweep ran: executor, workers, the runs of this
    session, its wall time [s] (None when interrupted) and runs per second."""
    ran = runs_now - runs_before
    return {
        "executor": executor.name,
        "workers": executor.workers,
        "runs_this_session": ran,
        "wall_time_s": round(wall_s, 3) if wall_s is not None else None,
        "runs_per_s": round(ran / wall_s, 4) if wall_s else None,
    }
