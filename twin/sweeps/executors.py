"""Executors: map a run function over runs, yielding each row as its run finishes.

An executor is anything with ``map_unordered(runs, fn) -> Iterator[row]`` that yields one row (a
dict with at least ``run``) per run, in any order. Three are built in: ``SerialExecutor`` (this
process), ``ProcessExecutor`` (a local pool of spawned processes, each of which dies with its
parent: ``PR_SET_PDEATHSIG``, and a watchdog thread where that is not available) and
``DaskExecutor`` (an existing Dask distributed scheduler).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from twin.errors import SweepError, WorkerLostError
from twin.sweeps.model import RunSpec
from twin.sweeps.runs import Row, RunFunction, base_row, describe, guarded

PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal the kernel sends this process when its parent exits."""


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


def worker_init(parent: int | None = None) -> None:
    """In each worker: leave Ctrl-C and SIGTERM to the parent (it stops the pool), and die
    with the parent, even when it is SIGKILLed (no orphan keeps computing).

    parent: the pool owner's pid, passed by it: a parent that died while this worker was still
        starting (before ``prctl``) is noticed too.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    parent = os.getppid() if parent is None else parent
    if os.getppid() != parent:  # the parent died while this worker was starting
        os._exit(1)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError):
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
        return
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


@contextlib.contextmanager
def children_ignore_sigint() -> Iterator[None]:
    """Processes started inside this block ignore SIGINT from their first instruction.

    ``worker_init`` ignores Ctrl-C in a worker, but only once the worker has imported what it
    needs: a Ctrl-C before that raised ``KeyboardInterrupt`` in its imports and printed a
    traceback. An ignored signal stays ignored across ``exec``, and Python leaves an ignored
    SIGINT alone at start-up, so the children are started with SIGINT ignored; this process
    blocks SIGINT meanwhile, so a Ctrl-C in the block is delivered when it ends, not lost. Off
    the main thread (where signal handlers cannot be set) the block changes nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    restorable = previous is not None  # None: a handler set outside Python, left as it is
    previous_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    if restorable:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        try:
            if restorable:
                signal.signal(signal.SIGINT, previous)
        finally:  # whatever happens above, this thread's mask is what it was
            signal.pthread_sigmask(signal.SIG_SETMASK, previous_mask)


def _watch_parent(parent: int, period_s: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(period_s)
    os._exit(1)


@dataclass
class ProcessExecutor:
    """A pool of ``workers`` spawned processes on this machine (each run is one task)."""

    workers: int
    name: str = "processes"

    def map_unordered(self, runs: Sequence[RunSpec], fn: RunFunction) -> Iterator[Row]:
        if not runs:
            return
        context = multiprocessing.get_context("spawn")
        pool = cf.ProcessPoolExecutor(self.workers, mp_context=context, initializer=worker_init,
                                   initargs=(os.getpid(),))
        with children_ignore_sigint():  # the workers are spawned by the first submits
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
