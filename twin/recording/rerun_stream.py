"""What one robot's and a fleet's ``run.rrd`` writers share (``rerun_sink``, ``rerun_fleet``).

``RerunStream`` holds the stream's lifecycle: open an explicit ``rr.RecordingStream`` saving to
the file, take blocks through a ``BlockOutlet``, buffer them and send once they span
``flush_every_s`` of simulated time (within 10 %, for loop jitter) or ``flush_every_wall_s`` of
wall time has passed since the last send, and close: send the rest, the final view and the
summary (last: its presence means closed), then a bounded flush and disconnect. A stream whose
file writer stopped (a write error such as a full disk) is abandoned (``ABANDONED``). A
subclass implements ``_send_blocks`` and ``_send_final_view``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from rerun.chunk import Chunk

from twin.recording import BlockOutlet
from twin.recording.json_values import json_default
from twin.recording.rerun_columns import segment_column, vector_column
from twin.recording.rerun_scene import TARGET_TRAIL
from twin.recording.target_track import target_xy_at
from twin.trace.columns import TraceBlock

APPLICATION_ID = "khepera_twin"

CLOSE_FLUSH_TIMEOUT_S = 10.0
"""Longest wait for the file writer at close [s]; a healthy one takes milliseconds."""

ABANDONED: list[rr.RecordingStream] = []
"""Streams whose file writer stopped (a write error such as a full disk). rerun 0.41 waits
forever to disconnect such a stream, also when it is garbage-collected or at interpreter exit,
so they are kept here and the process ends with ``os._exit`` (``twin.cli.entry``, the recorder
child)."""

__all__ = ["ABANDONED", "APPLICATION_ID", "CLOSE_FLUSH_TIMEOUT_S", "RerunStream"]


class RerunStream:
    """The lifecycle of a run.rrd stream (a TraceSink once a subclass sends its blocks).

    Args:
        path: the .rrd file to write.
        flush_every_s: simulated time to buffer before a send [s]; 0 sends every block.
        flush_every_wall_s: wall time after which buffered rows are sent regardless [s].
        background: take the blocks on a worker thread (``BlockWorker``) while the loop goes
            on; False does the work in the caller's thread.
    """

    def __init__(self, path: str | Path, *, flush_every_s: float = 2.0,
                 flush_every_wall_s: float = 0.25, background: bool = True) -> None:
        self.path = Path(path)
        self.flush_every_ns = round(float(flush_every_s) * 1e9)
        self.flush_every_wall_s = float(flush_every_wall_s)
        self.background = background
        self._outlet: BlockOutlet | None = None
        self._rec: rr.RecordingStream | None = None
        self._pending: list[TraceBlock] = []
        self._sent_until_ns: int | None = None
        self._sent_wall_s = 0.0
        self._extents: dict[str, tuple[float, float]] = {}
        self._trail_points: list[np.ndarray] = []
        self._target: Any = None
        self._target_points: list[np.ndarray] = []
        self._target_last: np.ndarray | None = None
        self._closed = False
        self._broken = False

    # ------------------------------------------------------------------ lifecycle
    def _start(self, recording_id: str, name: str, blueprint: Any) -> rr.RecordingStream:
        """The stream, saving to ``path`` with ``blueprint`` as its default, named ``name``."""
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        rec.save(self.path, default_blueprint=blueprint)
        rec.send_recording_name(name)
        self._rec = rec
        return rec

    def _take_blocks(self, rec: rr.RecordingStream) -> None:
        """Start writing what open logged and start taking blocks (``_accept``)."""
        rec.flush(timeout_sec=0)
        self._sent_wall_s = time.monotonic()
        self._outlet = BlockOutlet(self._accept, self.background, f"rerun-{self.path.name}")

    def write(self, block: TraceBlock) -> None:
        if self._rec is None or self._closed or self._outlet is None:
            return
        self._outlet.put(block)

    def close(self, summary: Mapping[str, Any] | None) -> None:
        """Send what is buffered, the final view and the summary, then write the footer. The
        file is completed even if the worker failed on the last block; that error is raised
        afterwards."""
        if self._rec is None or self._closed:
            return
        self._closed = True
        rec, failure = self._rec, None
        if self._outlet is not None:
            outlet, self._outlet = self._outlet, None
            try:
                outlet.finish()
            except Exception as error:
                failure = error
        try:
            if not self._broken:
                self._send_pending(flush=False, final=True)
                self._send_final_view(rec)
            if summary is not None and not self._broken:  # last: its presence means closed
                text = json.dumps(summary, indent=2, default=json_default, allow_nan=True)
                rec.log("run/summary", rr.TextDocument(text, media_type="text/plain"), static=True)
        finally:
            self._finish_stream(rec)
        if failure is not None:
            raise failure

    def _finish_stream(self, rec: rr.RecordingStream) -> None:
        """Flush (bounded) and disconnect; a stream whose writer stopped is abandoned instead."""
        if self._broken:
            return
        try:
            rec.flush(timeout_sec=CLOSE_FLUSH_TIMEOUT_S)
        except RuntimeError:
            self._abandon(rec)
            raise
        rec.disconnect()

    def _abandon(self, rec: rr.RecordingStream) -> None:
        """Mark the stream broken and keep it in ``ABANDONED`` (once)."""
        self._broken = True
        if not any(kept is rec for kept in ABANDONED):
            ABANDONED.append(rec)

    # ------------------------------------------------------------------ buffering
    def _accept(self, block: TraceBlock) -> None:
        """Buffer a block; send the buffer when it is due."""
        self._pending.append(block)
        if time.monotonic() - self._sent_wall_s >= self.flush_every_wall_s:
            self._send_pending(flush=True)  # a slow (real-time) run: write through at once
        elif self._spans_enough(block):
            self._send_pending(flush=False)  # a fast run: the next send follows in ms

    def _spans_enough(self, block: TraceBlock) -> bool:
        """Whether the buffered rows span flush_every_s (within 10 %, for loop jitter)."""
        if block.stop <= block.start:
            return False
        last = int(block.columns["t_ns"][-1])
        if self._sent_until_ns is None:
            first = next(b for b in self._pending if b.stop > b.start)
            self._sent_until_ns = int(first.columns["t_ns"][0])
        return last - self._sent_until_ns >= 0.9 * self.flush_every_ns

    def _send_pending(self, *, flush: bool, final: bool = False) -> None:
        """Send the buffered blocks (``_send_blocks``; ``final``: at close); ``flush`` also
        starts writing them to the file (without waiting). An error of rerun's (its file
        writer stopped) abandons the stream (``ABANDONED``)."""
        try:
            self._send_blocks(flush=flush, final=final)
        except RuntimeError:
            if self._rec is not None:
                self._abandon(self._rec)
            raise

    def _send_blocks(self, *, flush: bool, final: bool) -> None:
        raise NotImplementedError(f"{type(self).__name__}._send_blocks")

    def _send_final_view(self, rec: rr.RecordingStream) -> None:
        raise NotImplementedError(f"{type(self).__name__}._send_final_view")

    # ------------------------------------------------------------------ shared chunks
    def _widen(self, panel: str, extent: tuple[float, float] | None) -> None:
        """Widen the panel's running extent [lo, hi] by ``extent`` (None: no finite value)."""
        if extent is None:
            return
        old = self._extents.get(panel, extent)
        self._extents[panel] = (min(old[0], extent[0]), max(old[1], extent[1]))

    def _target_chunks(self, times: rr.TimeColumn,
                       columns: Mapping[str, np.ndarray]) -> list[Chunk]:
        """A moving H: the translation of ``world/target`` and ``world/circles`` per row, and
        H's trail, one two-point strip per row (as the robot's)."""
        assert self._target is not None
        hxy = target_xy_at(columns, self._target)
        self._target_points.append(hxy[::5].copy())  # beside the robot's trail points
        h3 = np.column_stack([hxy, np.zeros(len(hxy))])
        start = h3[0] if self._target_last is None else self._target_last
        self._target_last = h3[-1].copy()
        translation = rr.Transform3D.descriptor_translation()
        return [
            Chunk.from_columns("world/target", [times], [vector_column(translation, h3)]),
            Chunk.from_columns("world/circles", [times], [vector_column(translation, h3)]),
            Chunk.from_columns(TARGET_TRAIL, [times], [segment_column(start, h3)]),
        ]
