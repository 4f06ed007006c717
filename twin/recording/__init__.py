"""Recorders of a run (trace.csv, run.rrd, run.mcap), their read-back, and the PNG figures.

This module holds only what the recorders share (colours, event severities, the block worker
thread) and names the public API; the heavy modules (rerun, mcap, matplotlib) load on first use,
so importing the package, or ``recording.csv_sink``, stays cheap.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

from twin.lazy import lazy_attributes

RGB = tuple[int, int, int]

DESIRED_RGB: RGB = (46, 160, 67)
AUXILIARY_RGB: RGB = (230, 145, 30)
SAFETY_RGB: RGB = (214, 39, 40)
TARGET_RGB: RGB = (40, 40, 40)
ROBOT_RGB: RGB = (31, 119, 180)
TRAIL_RGB: RGB = (90, 150, 220)
MEASURED_RGB: RGB = (148, 103, 189)
REFERENCE_RGB: RGB = (140, 140, 140)
# The arena in the rerun viewer: mid-luminance colours, readable on its dark and light themes
# (contrast at least 2.5 against both backgrounds, tests/test_rerun_scene.py), each a distinct hue.
ROBOT_BODY_RGB: RGB = (200, 30, 160)
HEADING_RGB: RGB = (0, 150, 150)
ARENA_TARGET_RGB: RGB = (130, 130, 130)

ROBOT_PALETTE: tuple[tuple[str, RGB], ...] = (
    ("blue", (31, 119, 180)), ("magenta", (200, 30, 160)), ("cyan", (20, 165, 185)),
    ("purple", (130, 80, 200)), ("brown", (150, 95, 60)), ("olive", (110, 140, 40)),
    ("navy", (50, 70, 170)), ("pink", (235, 110, 180)),
)
"""A fleet's robot i is drawn in entry i mod 8 (run.rrd, run.mcap, the figures): hues apart from
the circles' green, orange and red."""


def robot_colour(index: int) -> tuple[str, RGB]:
    """(word, RGB) of a fleet's robot ``index`` (0-based)."""
    return ROBOT_PALETTE[index % len(ROBOT_PALETTE)]


_SEVERITY = {
    "aux_entry": "INFO",
    "aux_exit": "INFO",
    "watchdog_resume": "INFO",
    "saturation": "WARN",
    "stale_mocap": "WARN",
    "watchdog_stop": "WARN",
    "barrier_breach": "WARN",
    "safety_breach": "ERROR",
    "error": "ERROR",
}


def event_severity(kind: str) -> str:
    """``INFO``, ``WARN`` or ``ERROR`` for a kind of ``trace.EVENT_KINDS`` (unknown: INFO)."""
    return _SEVERITY.get(kind, "INFO")


_STOP = object()


class BlockWorker:
    """Runs ``handle(block)`` on a daemon thread, with one block in flight at a time.

    ``submit`` first waits until the previous block is done, so the file holds every block but
    the one just handed over (the same crash bound as writing in the caller's thread), then
    returns while the new one is written. MuJoCo releases the GIL while it steps, so the
    writing overlaps the physics. An exception from ``handle`` is raised again by the next
    ``submit`` or by ``finish``.
    """

    def __init__(self, handle: Callable[[Any], None], name: str) -> None:
        self._handle = handle
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=1)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is _STOP:
                    return
                if self._error is None:
                    self._handle(item)
            except BaseException as error:  # handed to the caller's thread
                self._error = error
            finally:
                self._queue.task_done()

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def submit(self, item: Any) -> None:
        self._queue.join()
        self._raise()
        self._queue.put(item)

    def finish(self) -> None:
        """Wait for the block in flight, stop the thread, raise its error if it had one."""
        self._queue.join()
        self._queue.put(_STOP)
        self._thread.join()
        self._raise()


class BlockOutlet:
    """Hands each block to ``handle``: on a ``BlockWorker`` thread when ``background``, else at
    once in the caller's thread. What every sink's ``write`` and ``close`` share."""

    def __init__(self, handle: Callable[[Any], None], background: bool, name: str) -> None:
        self._handle = handle
        self._worker = BlockWorker(handle, name) if background else None

    def put(self, block: Any) -> None:
        if self._worker is not None:
            self._worker.submit(block)
        else:
            self._handle(block)

    def finish(self) -> None:
        """Wait for the block in flight (if any) and stop the thread; raise its error."""
        worker, self._worker = self._worker, None
        if worker is not None:
            worker.finish()


_LAZY = {
    "RerunSink": "rerun_sink",
    "McapSink": "mcap_sink",
    "CsvSink": "csv_sink",
    "read_trace_csv": "csv_sink",
    "plot_run": "plots",
    "read_run": "readback",
    "read_rrd": "readback",
    "read_mcap": "readback",
    "FleetCsvSink": "fleet_csv",
    "FleetRerunSink": "rerun_fleet",
    "FleetMcapSink": "mcap_fleet",
    "plot_fleet_run": "plots_fleet",
}

__all__ = [*_LAZY, "ROBOT_PALETTE", "BlockOutlet", "BlockWorker", "event_severity",
           "robot_colour"]


__getattr__ = lazy_attributes(__name__, _LAZY)
