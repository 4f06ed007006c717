"""``run.rrd``: the trace as a rerun recording on the simulation clock, with a stored blueprint.

Layout of the recording (timeline ``sim_time``, integer nanoseconds, never the wall clock):

- ``world``: the static arena (``rerun_scene``), the robot frame ``world/robot`` (one
  Transform3D row per tick) carrying a static body and heading arrow, and ``world/trail``: one
  two-point LineStrips3D row per tick (from the previous tick's position to this one), shown
  accumulated by the 3D view's visible time range (start to cursor), so the trail ends at the
  robot at every cursor position and the file grows linearly with the run.
- ``plots/<panel>``: one multi-series Scalars entity per time-series panel (``rerun_panels``);
  one row per trace row; constant reference lines (r_d, r_a, r_s, delta, wheel limits) are
  series of the same entity; ``plots/law`` holds the law's own columns when it has any.
- ``events``: TextLog rows at the events' times; ``events_so_far``: at each event's time a text
  document listing the events up to then (the viewer shows the one at the cursor).
  ``run/info`` and ``run/summary``: static JSON text documents (the summary is written by
  ``close``; its absence means the run never closed).

A moving target (``[target] motion``) adds per tick the translation H(t) of the frames
``world/target`` and ``world/circles`` and H's trail ``world/target_trail`` (``rerun_scene``);
a still target's recording has none of these rows.

Everything temporal goes in as columns: one chunk per entity per send, all the chunks of a send
handed over in one ``send_chunks`` call (a per-row ``log`` would cost about 200 times more).
The blueprint is ``rerun_blueprint.build_blueprint``: stored at open with y ranges rerun fits
itself, and again at close with readable y ranges of the data sent (``panel_ranges``); the
viewer uses the last one stored.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from rerun.chunk import Chunk

from twin.recording.rerun_blueprint import build_blueprint, panel_ranges, top_view_eye
from twin.recording.rerun_columns import (
    TIMELINE,
    circle_points,
    heading_quaternions,
    scalar_column,
    segment_column,
    strip_column,
    time_column,
    vector_column,
)
from twin.recording.rerun_labels import arena_px_per_m, view_window
from twin.recording.rerun_panels import (
    PANELS,
    Columns,
    Constants,
    Panel,
    Series,
    panel_extent,
    panel_values,
    run_panels,
)
from twin.recording.rerun_scene import (
    EventsSoFar,
    log_static_scene,
    send_events,
    send_labels,
)
from twin.recording.rerun_stream import (
    ABANDONED,
    APPLICATION_ID,
    CLOSE_FLUSH_TIMEOUT_S,
    RerunStream,
)
from twin.recording.target_track import (
    label_window,
    moving_framing,
    relative_info,
    run_target_path,
)
from twin.scenario.target_motion import TargetPath
from twin.trace.columns import RunInfo

__all__ = [
    "ABANDONED", "APPLICATION_ID", "CLOSE_FLUSH_TIMEOUT_S", "PANELS", "TIMELINE", "Columns",
    "Constants", "Panel", "RerunSink", "Series", "build_blueprint", "circle_points",
    "heading_quaternions", "panel_values", "scalar_column", "send_events", "strip_column",
    "top_view_eye", "vector_column",
]  # fmt: skip


class RerunSink(RerunStream):
    """Streams a run into ``path`` (.rrd) through an explicit ``rr.RecordingStream`` (a TraceSink).

    Rows are buffered and sent once they span ``flush_every_s`` of simulated time, or at once
    (and flushed to the file) when ``flush_every_wall_s`` of wall time has passed since the last
    send. Each send costs a fixed ~0.1 ms per entity, so sending every 2 s of simulated time
    instead of every 0.5 s block cuts the cost of a fast (150x real time) twin run about
    threefold, while a real-time run (the lab) still writes every block through. A SIGKILL
    loses the rows not yet sent: less than ``flush_every_s`` of simulated time (milliseconds of
    wall time in a fast run) or ``flush_every_wall_s`` of wall time, plus the block in
    progress. The arguments are ``RerunStream``'s: path, flush_every_s [s], flush_every_wall_s
    [s], background.
    """

    def __init__(
        self, path: str | Path, *, flush_every_s: float = 2.0, flush_every_wall_s: float = 0.25,
        background: bool = True,
    ) -> None:
        super().__init__(path, flush_every_s=flush_every_s,
                         flush_every_wall_s=flush_every_wall_s, background=background)
        self._constants: Constants | None = None
        self._panels: tuple[Panel, ...] = PANELS
        self._trail_last: np.ndarray | None = None
        self._info: RunInfo | None = None
        self._target: TargetPath | None = None
        self._events = EventsSoFar()

    # ------------------------------------------------------------------ TraceSink
    def open(self, info: RunInfo) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._panels = run_panels(info)
        self._target = run_target_path_or_none(info)
        rec = self._start(info.recording_id, info.name, self._blueprint(info, None))
        self._info = info
        self._constants = Constants.from_info(info)
        log_static_scene(rec, info, self._panels)
        self._take_blocks(rec)

    def _send_final_view(self, rec: rr.RecordingStream) -> None:
        """The blueprint again, with readable y ranges of the data sent, and the circle labels
        placed off the whole trail (the viewer takes the last blueprint and the last static
        labels stored)."""
        if self._info is None:
            return
        trail = np.concatenate(self._trail_points) if self._trail_points else None
        if self._target is None:
            send_labels(rec, self._info, trail)
        else:  # labels in H's frame, off the robot's path relative to H, at the view's scale
            h_xy = np.concatenate(self._target_points) if self._target_points else None
            relative = None if trail is None or h_xy is None else trail - h_xy
            framed, points = self._framing(self._info, trail)
            scale = arena_px_per_m(framed, points)
            window = None if h_xy is None else label_window(view_window(framed, scale), h_xy)
            send_labels(rec, relative_info(self._info), relative, scale, window)
        ranges = panel_ranges(self._panels, self._extents)
        rec.send_blueprint(self._blueprint(self._info, trail, ranges), make_active=True,
                           make_default=True)

    def _blueprint(self, info: RunInfo, trail: np.ndarray | None,
                   ranges: Mapping[str, tuple[float, float]] | None = None) -> Any:
        """``build_blueprint``; with a moving target the top view frames H's whole path with
        its desired circle, the robot's start and the robot's path (``trail``) when known."""
        if self._target is None:
            return build_blueprint(info, self._panels, y_ranges=ranges, path_xy=trail)
        framed, points = self._framing(info, trail)
        return build_blueprint(framed, self._panels, y_ranges=ranges, path_xy=points)

    def _framing(self, info: RunInfo, trail: np.ndarray | None) -> tuple[RunInfo, np.ndarray]:
        """A moving target's top view (``target_track.moving_framing``)."""
        assert self._target is not None
        return moving_framing(info, self._target, trail)

    def _track(self, panel: Panel, values: np.ndarray) -> None:
        """Widen the panel's running extent by these rows'."""
        self._widen(panel.name, panel_extent(panel, values))

    # ------------------------------------------------------------------ sending
    def _send_blocks(self, *, flush: bool, final: bool) -> None:
        """Send the buffered rows and events (all of them, ``final`` or not)."""
        blocks, self._pending = self._pending, []
        self._sent_wall_s = time.monotonic()
        rows = [b for b in blocks if b.stop > b.start]
        events = [e for b in blocks for e in b.events]
        rec = self._rec
        assert rec is not None and self._constants is not None
        if rows:
            columns = {k: np.concatenate([b.columns[k] for b in rows]) for k in rows[0].columns}
            self._sent_until_ns = int(columns["t_ns"][-1])
            self._send_rows(rec, columns, self._constants)
        if events:
            send_events(rec, events)
            self._events.send(rec, events)
        if flush and (rows or events):
            rec.flush(timeout_sec=0)

    def _send_rows(self, rec: rr.RecordingStream, columns: Columns, k: Constants) -> None:
        """All entities of the buffered rows as chunks, handed over in one call."""
        times = time_column(columns["t_ns"])
        chunks = []
        for p in self._panels:
            values = panel_values(p, columns, k)
            self._track(p, values)
            chunks.append(Chunk.from_columns(p.entity, [times], [scalar_column(values)]))
        xy = np.column_stack([columns["x_m"], columns["y_m"], np.zeros(len(columns["x_m"]))])
        self._trail_points.append(xy[::5, :2].copy())  # every 5th tick: 0.1 s apart at 50 Hz
        chunks.append(Chunk.from_columns("world/robot", [times], [
            vector_column(rr.Transform3D.descriptor_translation(), xy),
            vector_column(rr.Transform3D.descriptor_quaternion(),
                          heading_quaternions(columns["heading_rad"])),
        ]))
        start = xy[0] if self._trail_last is None else self._trail_last
        self._trail_last = xy[-1].copy()
        chunks.append(Chunk.from_columns("world/trail", [times], [segment_column(start, xy)]))
        if self._target is not None:
            chunks += self._target_chunks(times, columns)
        rec.send_chunks(chunks)


def run_target_path_or_none(info: RunInfo) -> TargetPath | None:
    """The run's ``TargetPath`` when its target moves, else None (drawn static, as before)."""
    path = run_target_path(info)
    return path if path.moving else None
