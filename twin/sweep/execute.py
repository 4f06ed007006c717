"""Running a sweep's runs: the per-run worker function and the executors that map it over runs.

An executor is anything with ``map_unordered(runs, fn) -> Iterator[row]`` that yields one row (a
dict with at least ``run``) per run, in any order, as runs finish. Three are built in:
``SerialExecutor`` (this process), ``ProcessExecutor`` (a local pool of spawned processes) and
``DaskExecutor`` (an existing Dask distributed scheduler). A batched many-worlds executor only has
to provide the same method. ``run_sweep`` drives one into a ``ResultsTable``.

Rows are deterministic: a row depends only on its ``RunSpec`` (the run's scenario and derived seed),
never on which process ran it, so every executor and worker count gives the same table.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from twin.errors import TwinError
from twin.scenario import load_scenario
from twin.scenario.design import certificate_for, law_certificate
from twin.sim.loop import run_scenario
from twin.sweep.spec import RunSpec, SweepError
from twin.sweep.table import SUMMARY_COLUMNS, ResultsTable, is_breach, is_failed

Row = dict[str, Any]
RunFunction = Callable[[RunSpec], Row]
"""Maps one run to its table row; must be a module-level function (it is pickled by name)."""


class SweepInterruptedError(TwinError):
    """The sweep stopped early (Ctrl-C); the table holds every run that finished."""


class WorkerLostError(TwinError):
    """A worker process died (not an exception in a run): the runs it held are not recorded."""


# ----------------------------------------------------------------------------- one run


def describe(error: BaseException) -> str:
    """An exception as one line: ``TypeName: message``."""
    text = " | ".join(str(error).splitlines())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def base_row(run: RunSpec) -> Row:
    """The part of a row known before the run: index, seed, swept values; status ``failed``."""
    return {"run": run.index, "seed": run.seed, **dict(run.swept), "status": "failed"}


def prepare_row(row: Row, run: RunSpec) -> Any:
    """Load the run's scenario and fill what is known before simulating (initial condition,
    certificate) into ``row``; returns the scenario. Raises what the loader raises."""
    scenario = load_scenario(run.base, run.override_map())
    row["initial_range_m"] = scenario.initial_range_m
    row["initial_bearing_rad"] = scenario.initial_bearing_rad
    if scenario.controller.law in ("blf", "cao"):
        row.update(certificate_fields(certificate_for(scenario)))
    else:
        row.update(law_certificate_fields(scenario))
    return scenario


def execute_run(run: RunSpec, record_dir: str | None = None) -> Row:
    """Load, certify and simulate one run; never raises (an exception becomes status ``failed``).

    Args:
        run: the run (base scenario, overrides including the derived seed).
        record_dir: when given, the run is written as ``twin run`` writes it (scenario.toml,
            summary.json, trace.csv, run.rrd, run.mcap) into ``record_dir/<index>/``.
    """
    row = base_row(run)
    try:
        scenario = prepare_row(row, run)
        row.update(summary_fields(_simulate(scenario, run, record_dir)))
    except Exception as error:  # a run that raises is recorded, never stops the sweep
        row["status"], row["error"] = "failed", describe(error)
    return row


def _simulate(scenario: Any, run: RunSpec, record_dir: str | None) -> dict[str, Any]:
    """The run's summary dict, with or without ``twin run``'s recordings."""
    if record_dir is None:
        return run_scenario(scenario).summary
    from twin.recording.run_folder import execute, prepare_run_dir

    out_dir = prepare_run_dir(scenario, Path(record_dir) / f"run-{run.index:06d}")
    return execute(scenario, out_dir, record=True)


def certificate_fields(certificate: Any) -> Row:
    """The table's certificate columns: verdict, reasons, Theta membership, kappa thresholds.

    ``kappa_ratio`` = kappa / (k V delta^2 e^(-2 W0)), Theorem 6's threshold as printed;
    ``single_entry_proven``: kappa >= k V delta^2, the threshold the proof supports (see
    ``control.certificate``).
    """
    threshold = _finite_or_none(certificate.kappa_threshold)
    kappa = _finite_or_none(certificate.kappa)
    return {
        "certified": bool(certificate.certified),
        "certificate_reasons": [str(reason) for reason in certificate.reasons],
        "in_theta": bool(certificate.in_theta),
        "eta0": _finite_or_none(certificate.eta0),
        "guaranteed_min_range_m": _finite_or_none(certificate.guaranteed_min_range_m),
        "kappa_threshold": threshold,
        "kappa_ratio": kappa / threshold if threshold and kappa is not None else None,
        "single_entry_proven": bool(certificate.single_entry_proven),
    }


def law_certificate_fields(scenario: Any) -> Row:
    """The certificate columns for a user's law: its module's ``certify(scenario)`` verdict and
    reasons (not certified without one); the paper's quantities are None."""
    try:
        cert = law_certificate(scenario)
    except TwinError as error:
        cert = {"certified": False, "reasons": [str(error)]}
    if cert is None:
        cert = {"certified": False,
                "reasons": [f"no certificate for law {scenario.controller.law!r}"]}
    row: Row = dict.fromkeys(("eta0", "guaranteed_min_range_m", "kappa_threshold",
                              "kappa_ratio"))
    return {**row, "certified": cert.get("certified") is True,
            "certificate_reasons": [str(r) for r in cert.get("reasons", ())],
            "in_theta": False, "single_entry_proven": False}


def summary_fields(summary: dict[str, Any]) -> Row:
    """The table's columns from a ``summary.json`` dict (status and error included)."""
    out = {key: summary.get(key) for key in SUMMARY_COLUMNS if key in summary}
    expectations = summary.get("expectations") or []
    out["expectations_ok"] = all(bool(e.get("pass")) for e in expectations)
    out["status"] = "ok" if summary.get("status") == "ok" else "error"
    out["error"] = summary.get("error")
    return out


def _finite_or_none(value: Any) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def guarded(fn: RunFunction, run: RunSpec) -> Row:
    """``fn(run)``, turning anything it raises into a ``failed`` row (executors call this)."""
    try:
        row = fn(run)
    except Exception as error:
        row = {**base_row(run), "error": describe(error)}
    return row


# ----------------------------------------------------------------------------- executors


class Executor(Protocol):
    """Maps runs to rows; yields each row as its run finishes, in any order."""

    name: str
    workers: int

    def map_unordered(self, runs: Sequence[RunSpec], fn: RunFunction) -> Iterator[Row]: ...


@dataclass
class SerialExecutor:
    """Every run in this process, in index order."""

    name: str = "serial"
    workers: int = 1

    def map_unordered(self, runs: Sequence[RunSpec], fn: RunFunction) -> Iterator[Row]:
        for run in runs:
            yield guarded(fn, run)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool


@dataclass
class ProcessExecutor:
    """A pool of ``workers`` spawned processes on this machine (each run is one task)."""

    workers: int
    name: str = "processes"

    def map_unordered(self, runs: Sequence[RunSpec], fn: RunFunction) -> Iterator[Row]:
        if not runs:
            return
        context = multiprocessing.get_context("spawn")
        pool = cf.ProcessPoolExecutor(self.workers, mp_context=context, initializer=_ignore_sigint)
        futures = {pool.submit(guarded, fn, run): run for run in runs}
        clean = False
        try:
            for future in cf.as_completed(futures):
                try:
                    yield future.result()
                except cf.process.BrokenProcessPool as error:
                    raise WorkerLostError(f"a worker process died ({describe(error)})") from None
            clean = True
        finally:
            pool.shutdown(wait=clean, cancel_futures=True)
            if not clean:
                _terminate(pool)


def _terminate(pool: cf.ProcessPoolExecutor) -> None:
    """Stop a pool's worker processes now (Python 3.14 has ``terminate_workers``; 3.11 does not)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


@dataclass
class DaskExecutor:
    """An existing Dask distributed scheduler at ``address`` (``tcp://host:port``).

    Each run is one task (``pure=False``: always computed). A task that Dask itself fails (e.g. it
    killed a worker too often) is recorded as a failed run with Dask's error.
    """

    address: str
    name: str = "dask"
    workers: int = 0
    timeout_s: float = 30.0

    def map_unordered(self, runs: Sequence[RunSpec], fn: RunFunction) -> Iterator[Row]:
        from dask.distributed import as_completed

        with self._connect() as client:
            self.workers = sum(client.nthreads().values())
            futures = client.map(guarded, [fn] * len(runs), list(runs), pure=False)
            by_key = {future.key: run for future, run in zip(futures, runs, strict=True)}
            try:
                for future in as_completed(futures, loop=client.loop):
                    try:
                        row = future.result()
                    except Exception as error:
                        row = {**base_row(by_key[future.key]), "error": describe(error)}
                    future.release()
                    yield row
            finally:
                client.cancel(futures)

    def _connect(self) -> Any:
        """A client of the scheduler; ``SweepError`` (exit 2) when none answers in time."""
        from dask.distributed import Client

        try:
            return Client(self.address, timeout=self.timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as error:
            rule = f"no Dask scheduler answered within {self.timeout_s:g} s ({describe(error)})"
            raise SweepError("--scheduler", self.address, rule) from None


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """``DaskExecutor`` for a scheduler address, else processes (default: all cores), or serial."""
    if scheduler:
        return DaskExecutor(scheduler)
    count = workers if workers is not None else available_cores()
    return SerialExecutor() if count <= 1 else ProcessExecutor(count)


# ----------------------------------------------------------------------------- the sweep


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

