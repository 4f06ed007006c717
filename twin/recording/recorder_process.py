"""The recorders in a child process: a TraceSink that forwards every block to ``python -m
twin.recording.recorder_child``, which owns the real sinks (trace.csv, run.rrd, run.mcap).

Why a process: writer *threads* hold the GIL, so an offline loop waits for them after every
``mj_step``; a child process has its own interpreter and, on a second core, costs the loop one
pickle and one ``os.write`` per block.

The wire format and the sink specs are in ``recorder_wire``, the child in ``recorder_child``.
The child answers only when something fails: one JSON line per failing sink on its stdout
(``{"sink", "path", "error"}``), then it exits with status 1.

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
import select
import signal
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twin.errors import RecordingError
from twin.recording.recorder_wire import (
    ABANDONED,
    PIPE_BYTES,
    SINK_KINDS,
    Layout,
    SinkSpec,
    SinkSpecError,
    block_layout,
    frame,
    pack_block,
    unpack_block,
)

if TYPE_CHECKING:
    from twin.trace.columns import RunInfo, TraceBlock

__all__ = [
    "ABANDONED", "SINK_KINDS", "Layout", "RecorderProcess", "SinkSpec", "SinkSpecError",
    "block_layout", "pack_block", "unpack_block",
]  # fmt: skip

_DEFERRED = frozenset({signal.SIGINT})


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
            [sys.executable, "-m", "twin.recording.recorder_child"],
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
        self._send(frame(("open", info, self.specs)))

    def write(self, block: TraceBlock) -> None:
        """Forward one block: one pickle and one ``os.write`` (the child drains the pipe). A
        child that has ended (it exits after reporting a failure) shows as a broken pipe."""
        if self._proc is None or self._done:
            return
        names, layout = tuple(block.columns), None
        if names != self._names:
            self._names, layout = names, block_layout(block)
        self._send(frame(("write", pack_block(block, layout))))

    def close(self, summary: Mapping[str, Any] | None) -> None:
        """Send the summary and wait until the child has written and closed every file."""
        if self._proc is None or self._done:
            return
        self._send(frame(("close", summary)))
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
    """This environment, with the folder holding this ``twin`` first on PYTHONPATH, so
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
