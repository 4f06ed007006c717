"""The recorder child: ``python -m twin.recording.recorder_child``, started by
``RecorderProcess``. It drains its stdin on a thread from the first instant (before numpy or
rerun are imported), rebuilds each block and feeds the real sinks in order; it reports a failing
sink as one JSON line on its stdout and exits 1, and it finalises every file (``ABANDONED``)
when its input ends without ``close``.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import queue
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from typing import IO, TYPE_CHECKING, Any

from twin.recording.recorder_wire import (
    ABANDONED,
    HEADER,
    PIPE_BYTES,
    Layout,
    SinkSpec,
    unpack_block,
)

if TYPE_CHECKING:  # numpy only after the reader thread has started
    from twin.trace.columns import RunInfo, TraceBlock, TraceSink

POLL_S = 0.02
"""How often the child empties the pipe [s]; 1 MiB holds most of a second of a 150x real-time
run's blocks (about 1.3 MB/s)."""


class _Recorder:
    """The child's loop over the messages: the sinks in order, the time they have reached."""

    def __init__(self, report: IO[str]) -> None:
        self.report = report
        self.sinks: list[tuple[SinkSpec, TraceSink]] = []
        self.last_ns = 0
        self.rows = 0
        self.layout: Layout | None = None
        self.law_columns: tuple[str, ...] = ()

    def serve(self, frames: Iterator[bytes | None]) -> int:
        """Exit status: 0 closed as asked (or finalised after the parent died), 1 a sink
        failed."""
        for payload in frames:
            if payload is None:
                self.abandon(ABANDONED)
                return 0
            message = pickle.loads(payload)
            kind = message[0]
            if kind == "close":
                return self.close(message[1])
            if kind == "open":
                ok = self.open(message[1], message[2])
            else:
                ok = self.write(self.unpack(message[1]))
            if not ok:
                return 1
        return 0

    def open(self, info: RunInfo, specs: Sequence[SinkSpec]) -> bool:
        self.law_columns = tuple(getattr(info, "law_columns", ()))
        for spec in specs:
            try:
                sink = spec.build()
                sink.open(info)
            except Exception as error:
                self.fail(spec, None, error)
                return False
            self.sinks.append((spec, sink))
        return True

    def unpack(self, packed: tuple) -> TraceBlock:
        if packed[2] is not None:
            self.layout = packed[2]
        return unpack_block(packed, self.layout)

    def write(self, block: TraceBlock) -> bool:
        if block.stop > block.start:
            self.last_ns = max(self.last_ns, int(block.columns["t_ns"][-1]))
            self.rows = block.stop
        if block.events:
            self.last_ns = max(self.last_ns, max(e.t_ns for e in block.events))
        for spec, sink in self.sinks:
            try:
                sink.write(block)
            except Exception as error:
                self.fail(spec, sink, error)
                return False
        return True

    def close(self, summary: Mapping[str, Any] | None) -> int:
        status = 0
        for spec, sink in self.sinks:
            try:
                sink.close(summary)
            except Exception as error:
                self.tell(spec, error)
                status = 1
        self.sinks = []
        return status

    def tell(self, spec: SinkSpec, error: BaseException) -> None:
        line = json.dumps({"sink": spec.kind, "path": str(spec.path),
                           "error": f"{type(error).__name__}: {error}"})
        try:
            self.report.write(line + "\n")
            self.report.flush()
        except OSError:
            pass  # the parent is gone; the files carry the error event

    def fail(self, spec: SinkSpec, sink: TraceSink | None, error: BaseException) -> None:
        """Report, close the failed sink as it can, finalise the others with an error event."""
        self.tell(spec, error)
        self.sinks = [(s, k) for s, k in self.sinks if k is not sink]
        if sink is not None:
            with contextlib.suppress(Exception):  # reported already; the file is what it is
                sink.close(None)
        self.abandon(f"recording failed: {spec.kind} sink {spec.path}: "
                     f"{type(error).__name__}: {error}")

    def abandon(self, message: str) -> None:
        """One last block with an ``error`` event at ``last_ns``, then close without summary."""
        from twin.trace.columns import Event, trace_columns

        columns = trace_columns(self.law_columns)
        names, dtypes = self.layout or (tuple(c.name for c in columns),
                                        tuple(_dtype_str(c.dtype) for c in columns))
        event = Event(self.last_ns, "error", message, {})
        empty = (self.rows, self.rows, (names, dtypes), b"", (event,))
        for spec, sink in list(self.sinks):
            try:
                sink.write(unpack_block(empty, (names, dtypes)))
            except Exception as error:
                self.tell(spec, error)
        self.close(None)


def _dtype_str(dtype: str) -> str:
    import numpy as np

    return np.dtype(dtype).str


def _drain(fd: int, inbox: queue.SimpleQueue, poll_s: float = POLL_S) -> None:
    """Move what the pipe holds into ``inbox`` every ``poll_s`` [s]; ``None`` at end of input.

    Polling, not a blocking read: a reader asleep in ``read`` is woken by every write, and the
    wake-up lands on the writer (measured: a mean 0.16 ms per ``os.write`` instead of 2 us).
    """
    os.set_blocking(fd, False)
    try:
        while True:
            try:
                chunk = os.read(fd, PIPE_BYTES)
            except BlockingIOError:
                time.sleep(poll_s)
                continue
            if not chunk:
                return
            inbox.put(chunk)
    finally:
        inbox.put(None)


def _frames(inbox: queue.SimpleQueue) -> Iterator[bytes | None]:
    """Whole frames from the chunks in ``inbox``, then ``None`` at end of input (a frame cut
    short by a killed parent is dropped)."""
    buffer, start = bytearray(), 0
    while True:
        chunk = inbox.get()
        if chunk is None:
            yield None
            return
        buffer += chunk
        while len(buffer) - start >= HEADER.size:
            (size,) = HEADER.unpack_from(buffer, start)
            end = start + HEADER.size + size
            if len(buffer) < end:
                break
            yield bytes(buffer[start + HEADER.size:end])
            start = end
        del buffer[:start]
        start = 0


def main() -> int:
    """The child: drain stdin on a thread from the start, then serve the sinks."""
    report = os.fdopen(os.dup(sys.stdout.fileno()), "w", encoding="utf-8")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # stray prints must not reach the report
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    threading.Thread(target=_drain, args=(sys.stdin.fileno(), inbox), name="recorder-stdin",
                     daemon=True).start()
    recorder = _Recorder(report)
    try:
        return recorder.serve(_frames(inbox))
    except Exception as error:  # a bug here must still reach the parent as a report
        report.write(json.dumps({"sink": "recorder", "path": "-",
                                 "error": f"{type(error).__name__}: {error}"}) + "\n")
        report.flush()
        recorder.close(None)
        return 1


if __name__ == "__main__":
    status = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # The child is a process of its own: every sink is closed by now, and skipping the
    # interpreter's teardown keeps a rerun stream whose file writer stopped (a full disk) from
    # waiting forever to disconnect (``rerun_stream.ABANDONED``).
    os._exit(status)
