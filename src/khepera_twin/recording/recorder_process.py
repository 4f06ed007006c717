"""The recorders in a child process: a TraceSink that forwards every block to ``python -m
khepera_twin.recording.recorder_process``, which owns the real sinks (trace.csv, run.rrd, run.mcap).

Why a process: writer *threads* hold the GIL, so an offline loop waits for them after every
``mj_step``; a child process has its own interpreter and, on a second core, costs the loop one
pickle and one ``os.write`` per block.

Wire format on the child's stdin: frames of an 8-byte little-endian length and a pickle
(protocol 5) of ``("open", info, specs)``, ``("write", packed_block)`` or ``("close", summary)``.
A packed block carries its columns as one byte string (``pack_block``), ten times cheaper to
pickle than a dict of arrays. The child answers only when something fails: one JSON line per
failing sink on its stdout (``{"sink", "path", "error"}``), then it exits with status 1.

Crash semantics (the child runs in its own session, so a terminal's Ctrl-C reaches only the run
process, which then closes the recording with its summary):

- a sink raises in the child: the child reports it, appends an ``error`` event to the other
  sinks, closes them without a summary and exits 1; the parent's next ``write`` (or ``close``)
  raises ``RecordingError`` naming the sink, its file and the child's message.
- the parent dies (SIGKILL): the child reads end-of-file without ``close``, appends one block
  with the event ``ABANDONED`` at the last time it holds, and closes every sink with
  ``summary=None``: run.rrd verifies, run.mcap has its footer, nothing is truncated.
- both die at once: the files end at their last flush, as with in-process sinks.
- the child stops reading (the pipe stays full for ``close_timeout_s``) or does not finish
  within it after ``close``: the parent kills it and raises ``RecordingError``.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import queue
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from khepera_twin.exceptions import RecordingError

if TYPE_CHECKING:  # the child imports numpy only after its reader thread has started
    from khepera_twin.trace import RunInfo, TraceBlock, TraceSink

SINK_KINDS = ("csv", "rerun", "mcap")
ABANDONED = "the run process ended without closing the recording (killed?)"
PIPE_BYTES = 1 << 20
"""Requested capacity of the pipe to the child [bytes] (Linux caps it at pipe-max-size)."""
POLL_S = 0.02
"""How often the child empties the pipe [s]; 1 MiB holds most of a second of a 150x real-time
run's blocks (about 1.3 MB/s)."""

_HEADER = struct.Struct("<Q")
_PROTOCOL = 5
_DEFERRED = frozenset({signal.SIGINT})


class SinkSpecError(RecordingError, ValueError):
    """A ``SinkSpec`` field breaks its rule."""

    def __init__(self, field: str, value: Any, rule: str) -> None:
        self.field, self.value, self.rule = field, value, rule
        super().__init__(f"SinkSpec.{field} = {value!r}: {rule}")


@dataclass(frozen=True)
class SinkSpec:
    """A sink the child builds: ``kind`` in ``SINK_KINDS`` and the file it writes."""

    kind: str
    path: Path

    def __post_init__(self) -> None:
        if self.kind not in SINK_KINDS:
            raise SinkSpecError("kind", self.kind, f"must be one of {', '.join(SINK_KINDS)}")
        object.__setattr__(self, "path", Path(self.path))

    def build(self) -> TraceSink:
        """The sink itself, writing in the caller's thread (imports its library here)."""
        if self.kind == "csv":
            from khepera_twin.recording.csv_sink import CsvSink

            return CsvSink(self.path, background=False)
        if self.kind == "rerun":
            from khepera_twin.recording.rerun_sink import RerunSink

            return RerunSink(self.path, background=False)
        from khepera_twin.recording.mcap_sink import McapSink

        return McapSink(self.path, background=False)


# ----------------------------------------------------------------------------- blocks on the wire
Layout = tuple[tuple[str, ...], tuple[str, ...]]
"""Column names and numpy dtype strings of a block, in order."""


def block_layout(block: TraceBlock) -> Layout:
    return tuple(block.columns), tuple(a.dtype.str for a in block.columns.values())


def pack_block(block: TraceBlock, layout: Layout | None) -> tuple:
    """A ``TraceBlock`` as (start, stop, layout, column bytes, events). ``layout`` is sent
    only when it changes (``None`` otherwise): working out dtype strings costs more than the
    bytes themselves."""
    data = b"".join([a.tobytes() for a in block.columns.values()])
    return block.start, block.stop, layout, data, block.events


def unpack_block(packed: tuple, layout: Layout) -> TraceBlock:
    """The ``TraceBlock`` of ``pack_block``: read-only columns over the received bytes."""
    import numpy as np

    from khepera_twin.trace import TraceBlock

    start, stop, sent, data, events = packed
    names, dtypes = sent or layout
    n, offset, columns = stop - start, 0, {}
    for name, dtype in zip(names, dtypes, strict=True):
        array = np.frombuffer(data, dtype=dtype, count=n, offset=offset)
        columns[name] = array
        offset += array.nbytes
    return TraceBlock(start, stop, columns, tuple(events))


def _frame(message: tuple) -> bytes:
    payload = pickle.dumps(message, protocol=_PROTOCOL)
    return _HEADER.pack(len(payload)) + payload


# ----------------------------------------------------------------------------- the parent's side
class RecorderProcess:
    """A TraceSink whose sinks live in a child process (see the module docstring).

    Args:
        specs: the sinks, built and called in this order by the child.
        close_timeout_s: how long ``close`` (or a failure report) may wait for the child to
            finish writing [s]; then it is killed and ``RecordingError`` raised.
    """

    def __init__(self, specs: Sequence[SinkSpec], *, close_timeout_s: float = 120.0) -> None:
        self.specs = tuple(specs)
        self.close_timeout_s = float(close_timeout_s)
        self._proc: subprocess.Popen | None = None
        self._fd = -1
        self._done = False  # closed, or its failure already raised
        self._names: tuple[str, ...] = ()

    @property
    def pid(self) -> int | None:
        """The child's process id once ``open`` started it."""
        return None if self._proc is None else self._proc.pid

    def open(self, info: RunInfo) -> None:
        if self._proc is not None:
            raise RecordingError("RecorderProcess.open: already open")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "khepera_twin.recording.recorder_process"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0, start_new_session=True,
            env=_child_environment(),
        )
        self._fd = self._proc.stdin.fileno()
        os.set_blocking(self._fd, False)  # a full pipe is waited on with a timeout (``_send``)
        try:
            import fcntl

            fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        except (ImportError, AttributeError, OSError):
            pass  # a smaller pipe only means the child's reader thread must keep up sooner
        self._send(_frame(("open", info, self.specs)))

    def write(self, block: TraceBlock) -> None:
        """Forward one block: one pickle and one ``os.write`` (the child drains the pipe). A
        child that has ended (it exits after reporting a failure) shows as a broken pipe."""
        if self._proc is None or self._done:
            return
        names, layout = tuple(block.columns), None
        if names != self._names:
            self._names, layout = names, block_layout(block)
        self._send(_frame(("write", pack_block(block, layout))))

    def close(self, summary: Mapping[str, Any] | None) -> None:
        """Send the summary and wait until the child has written and closed every file."""
        if self._proc is None or self._done:
            return
        self._send(_frame(("close", summary)))
        self._done = True
        self._finish()

    # ------------------------------------------------------------------ helpers
    def _send(self, frame: bytes) -> None:
        """Write the whole frame; SIGINT waits until it is out (a torn frame would garble the
        rest of the stream: Ctrl-C is followed by the final block and ``close``). A full pipe
        is waited on for at most ``close_timeout_s``: a child that stopped reading is killed."""
        view = memoryview(frame)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, _DEFERRED)
        try:
            while view:
                try:
                    view = view[os.write(self._fd, view):]
                except BlockingIOError:
                    if not select.select([], [self._fd], [], self.close_timeout_s)[1]:
                        break
        except BrokenPipeError:
            pass  # the child is gone: its report says why
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        if view:
            if self._proc.poll() is None:
                self._stalled()
            self._fail()

    def _stalled(self) -> None:
        self._done = True
        self._proc.kill()
        self._proc.wait()
        raise RecordingError(f"recorder process stopped reading for {self.close_timeout_s:g} s:"
                             " killed")

    def _fail(self) -> None:
        self._done = True
        self._finish()
        raise RecordingError(f"recorder process exited with status {self._proc.returncode}"
                             " before the recording was closed")

    def _finish(self) -> None:
        """End of input, wait for the child, raise what it reported."""
        proc = self._proc
        assert proc is not None
        with contextlib.suppress(BrokenPipeError):
            proc.stdin.close()
        try:
            proc.wait(timeout=self.close_timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise RecordingError(f"recorder process did not finish within "
                                 f"{self.close_timeout_s:g} s: killed") from None
        report = proc.stdout.read().decode("utf-8", errors="replace")
        proc.stdout.close()
        if proc.returncode != 0:
            raise RecordingError(_describe_failure(report, proc.returncode))


def _child_environment() -> dict[str, str]:
    """This environment, with the folder holding this ``khepera_twin`` first on PYTHONPATH, so
    the child imports the same package as the parent however the parent found it."""
    package_root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
    return env


def _describe_failure(report: str, returncode: int) -> str:
    problems = []
    for line in report.splitlines():
        try:
            item = json.loads(line)
            problems.append(f"{item['sink']} sink {item['path']}: {item['error']}")
        except (ValueError, KeyError, TypeError):
            problems.append(line)
    status = (f"killed by signal {-returncode}" if returncode < 0
              else f"exit status {returncode}")
    if not problems:
        return f"recorder process failed ({status}) without a report"
    return f"recorder process ({status}): " + "; ".join(problems)


# ----------------------------------------------------------------------------- the child's side
class _Recorder:
    """The child's loop over the messages: the sinks in order, the time they have reached."""

    def __init__(self, report: IO[str]) -> None:
        self.report = report
        self.sinks: list[tuple[SinkSpec, TraceSink]] = []
        self.last_ns = 0
        self.rows = 0
        self.layout: Layout | None = None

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
        from khepera_twin.trace import COLUMNS, Event

        names, dtypes = self.layout or (tuple(c.name for c in COLUMNS),
                                        tuple(_dtype_str(c.dtype) for c in COLUMNS))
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
        while len(buffer) - start >= _HEADER.size:
            (size,) = _HEADER.unpack_from(buffer, start)
            end = start + _HEADER.size + size
            if len(buffer) < end:
                break
            yield bytes(buffer[start + _HEADER.size:end])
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
    from khepera_twin.recording import recorder_process

    sys.exit(recorder_process.main())
