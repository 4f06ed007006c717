"""``run.rrd``: the trace as a rerun recording on the simulation clock, with a stored blueprint.

Layout of the recording (timeline ``sim_time``, integer nanoseconds, never the wall clock):

- ``world``: static arena (target ``world/target``, circles ``world/circles/{desired,auxiliary,
  safety}``), the robot frame ``world/robot`` (one Transform3D row per tick) carrying a static
  body and heading arrow, and ``world/trail``: one LineStrips3D segment per send (the points
  since the previous send), shown accumulated by the 3D view's visible time range, so the file
  grows linearly with the run.
- ``plots/<panel>``: one multi-series Scalars entity per time-series panel (see ``PANELS``); one
  row per trace row; constant reference lines (r_d, r_a, r_s, delta, wheel limits) are series
  of the same entity.
- ``events``: TextLog rows at the events' times. ``run/info`` and ``run/summary``: static JSON
  text documents (the summary is written by ``close``; its absence means the run never closed).

Everything temporal goes in as columns: one chunk per entity per send, all the chunks of a send
handed over in one ``send_chunks`` call (a per-row ``log`` would cost about 200 times more).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import Chunk

from twin.recording import (
    AUXILIARY_RGB,
    DESIRED_RGB,
    MEASURED_RGB,
    REFERENCE_RGB,
    RGB,
    ROBOT_RGB,
    SAFETY_RGB,
    TARGET_RGB,
    TRAIL_RGB,
    BlockOutlet,
    event_severity,
)
from twin.trace.columns import Event, RunInfo, TraceBlock

TIMELINE = "sim_time"
APPLICATION_ID = "khepera_twin"
BODY_HEIGHT_M = 0.05
HEADING_ARROW_M = 0.12

Columns = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class Constants:
    """Fixed numbers of a run drawn as reference lines: radii [m], delta [-], wheel limit [m/s],
    the bearing of the goal equilibrium [rad] (pi/2 clockwise, 3 pi/2 anticlockwise)."""

    desired_m: float
    auxiliary_m: float
    safety_m: float
    delta: float
    wheel_limit_mps: float
    goal_bearing_rad: float

    @classmethod
    def from_info(cls, info: RunInfo) -> Constants:
        g, controller = info.geometry, dict(info.scenario.get("controller", {}))
        direction = controller.get("direction", "cw")
        return cls(
            desired_m=float(g["desired_m"]),
            auxiliary_m=float(g["auxiliary_m"]),
            safety_m=float(g["safety_m"]),
            delta=float(controller.get("delta", math.nan)),
            wheel_limit_mps=float(g.get("wheel_limit_mps", math.nan)),
            goal_bearing_rad=math.pi / 2 if direction == "cw" else 3 * math.pi / 2,
        )


@dataclass(frozen=True)
class Series:
    """One line of a panel: legend label, colour, width [ui points] and its values per row."""

    label: str
    color: RGB
    values: Callable[[Columns, Constants], np.ndarray | float]
    width: float = 1.5


@dataclass(frozen=True)
class Panel:
    """One time-series view: entity ``plots/<name>`` with its series in order."""

    name: str
    title: str
    series: tuple[Series, ...]

    @property
    def entity(self) -> str:
        return f"plots/{self.name}"


def _col(name: str) -> Callable[[Columns, Constants], np.ndarray]:
    return lambda c, k: c[name]


def _const(attr: str, sign: float = 1.0) -> Callable[[Columns, Constants], float]:
    return lambda c, k: sign * getattr(k, attr)


def _barrier_margin(c: Columns, k: Constants) -> np.ndarray:
    """delta^2 - eta^2 (the BLF's denominator; it must stay positive) [-]."""
    return k.delta**2 - c["eta"] ** 2


def _ref(label: str, attr: str, color: RGB = REFERENCE_RGB, sign: float = 1.0) -> Series:
    return Series(label, color, _const(attr, sign), width=1.0)


PANELS: tuple[Panel, ...] = (
    Panel("range", "Range r [m]", (
        Series("r (true)", ROBOT_RGB, _col("range_m")),
        Series("r (measured)", MEASURED_RGB, _col("range_meas_m"), width=1.0),
        _ref("r_d", "desired_m", DESIRED_RGB),
        _ref("r_a", "auxiliary_m", AUXILIARY_RGB),
        _ref("r_s", "safety_m", SAFETY_RGB),
    )),
    Panel("range_rate", "Range-rate estimate [m/s]", (
        Series("dr/dt (estimate)", ROBOT_RGB, _col("range_rate_est_mps")),
    )),
    Panel("bearing", "Bearing θ [rad]", (
        Series("θ (true)", ROBOT_RGB, _col("bearing_rad")),
        _ref("goal θ", "goal_bearing_rad"),
    )),
    Panel("turn_rate", "Turn-rate command Ω [rad/s]", (
        Series("Ω", ROBOT_RGB, _col("turn_rate_cmd_radps")),
    )),
    Panel("wheels", "Wheel speeds [m/s]", (
        Series("left command", (31, 119, 180), _col("wheel_left_cmd_mps"), width=1.0),
        Series("right command", (255, 127, 14), _col("wheel_right_cmd_mps"), width=1.0),
        Series("left rim", (23, 190, 207), _col("wheel_left_mps")),
        Series("right rim", (214, 39, 40), _col("wheel_right_mps")),
        _ref("+limit", "wheel_limit_mps"),
        _ref("-limit", "wheel_limit_mps", sign=-1.0),
    )),
    Panel("eta", "η [-]", (
        Series("η (controller)", ROBOT_RGB, _col("eta")),
        Series("η (true)", MEASURED_RGB, _col("eta_true"), width=1.0),
        _ref("δ", "delta", SAFETY_RGB),
    )),
    Panel("barrier_margin", "Barrier margin δ² − η² [-]", (
        Series("δ² − η²", ROBOT_RGB, _barrier_margin),
        Series("0", SAFETY_RGB, lambda c, k: 0.0, width=1.0),
    )),
)


_FLOAT_ITEM = pa.field("item", pa.float32(), nullable=False)


class _Arrow:
    """A ready pyarrow array as a rerun ``ComponentBatchLike`` (skips per-call conversion)."""

    def __init__(self, array: pa.Array) -> None:
        self._array = array

    def as_arrow_array(self) -> pa.Array:
        return self._array


def scalar_column(values: np.ndarray) -> rr.ComponentColumn:
    """An (n, k) float array as a Scalars column: n rows of k series each."""
    n, k = values.shape
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).reshape(-1))
    offsets = np.arange(0, n * k + 1, k, dtype=np.int32)
    return rr.ComponentColumn(rr.Scalars.descriptor_scalars(), _Arrow(flat), offsets=offsets)


def _vectors(values: np.ndarray) -> pa.FixedSizeListArray:
    """(n, k) numbers as rerun's Vec3D / Quaternion datatype: k non-null float32 per item."""
    k = values.shape[1]
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, type=pa.list_(_FLOAT_ITEM, k))


def vector_column(descriptor: Any, values: np.ndarray) -> rr.ComponentColumn:
    """One (k,)-vector per row (e.g. Transform3D translation, quaternion)."""
    n = len(values)
    return rr.ComponentColumn(descriptor, _Arrow(_vectors(values)),
                              offsets=np.arange(n + 1, dtype=np.int32))


def strip_column(points: np.ndarray) -> rr.ComponentColumn:
    """A single row holding one 3-D line strip through ``points`` (m, 3)."""
    inner = _vectors(points)
    strip = pa.ListArray.from_arrays(
        pa.array([0, len(points)], type=pa.int32()), inner,
        type=pa.list_(pa.field("item", inner.type, nullable=False)),
    )
    return rr.ComponentColumn(rr.LineStrips3D.descriptor_strips(), _Arrow(strip),
                              offsets=np.array([0, 1], dtype=np.int32))


def panel_values(panel: Panel, columns: Columns, constants: Constants) -> np.ndarray:
    """The (n, len(series)) values of one panel for the given rows."""
    n = len(columns["t_ns"])
    out = np.empty((n, len(panel.series)), dtype=np.float64)
    for j, series in enumerate(panel.series):
        out[:, j] = series.values(columns, constants)
    return out


def heading_quaternions(heading_rad: np.ndarray) -> np.ndarray:
    """Rotations about +z by psi as (x, y, z, w) quaternions, shape (n, 4)."""
    half = 0.5 * np.asarray(heading_rad, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.column_stack([zeros, zeros, np.sin(half), np.cos(half)])


def circle_points(center_xy: Sequence[float], radius_m: float, count: int = 181) -> np.ndarray:
    """Closed polyline of a circle in the z = 0 plane, shape (count, 3) [m]."""
    angle = np.linspace(0.0, 2 * math.pi, count)
    return np.column_stack([
        center_xy[0] + radius_m * np.cos(angle),
        center_xy[1] + radius_m * np.sin(angle),
        np.zeros(count),
    ])


def _time_column(t_ns: np.ndarray) -> rr.TimeColumn:
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t_ns, dtype=np.int64).astype("m8[ns]"))


def _rgb(color: RGB) -> list[int]:
    return list(color)


class RerunSink:
    """Streams a run into ``path`` (.rrd) through an explicit ``rr.RecordingStream`` (a TraceSink).

    Rows are buffered and sent once they span ``flush_every_s`` of simulated time, or at once
    (and flushed to the file) when ``flush_every_wall_s`` of wall time has passed since the last
    send. Each send costs a fixed ~0.1 ms per entity, so sending every 2 s of simulated time
    instead of every 0.5 s block cuts the cost of a fast (150x real time) twin run about
    threefold, while a real-time run (the lab) still writes every block through. A SIGKILL
    loses the rows not yet sent: less than ``flush_every_s`` of simulated time (milliseconds of
    wall time in a fast run) or ``flush_every_wall_s`` of wall time, plus the block in
    progress.

    Args:
        path: the .rrd file to write.
        flush_every_s: simulated time to buffer before a send [s]; 0 sends every block.
        flush_every_wall_s: wall time after which buffered rows are sent regardless [s].
        background: take the blocks on a worker thread (``BlockWorker``) while the loop goes
            on; False does the work in the caller's thread.
    """

    def __init__(
        self, path: str | Path, *, flush_every_s: float = 2.0, flush_every_wall_s: float = 0.25,
        background: bool = True,
    ) -> None:
        self.path = Path(path)
        self.flush_every_ns = round(float(flush_every_s) * 1e9)
        self.flush_every_wall_s = float(flush_every_wall_s)
        self.background = background
        self._outlet: BlockOutlet | None = None
        self._rec: rr.RecordingStream | None = None
        self._constants: Constants | None = None
        self._pending: list[TraceBlock] = []
        self._sent_until_ns: int | None = None
        self._sent_wall_s = 0.0
        self._trail_last: np.ndarray | None = None
        self._closed = False

    # ------------------------------------------------------------------ TraceSink
    def open(self, info: RunInfo) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=info.recording_id)
        rec.save(self.path, default_blueprint=build_blueprint(info))
        rec.send_recording_name(info.name)
        self._rec = rec
        self._constants = Constants.from_info(info)
        log_static_scene(rec, info)
        rec.flush(timeout_sec=0)
        self._sent_wall_s = time.monotonic()
        self._outlet = BlockOutlet(self._accept, self.background, f"rerun-{self.path.name}")

    def write(self, block: TraceBlock) -> None:
        if self._rec is None or self._closed or self._outlet is None:
            return
        self._outlet.put(block)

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

    def close(self, summary: Mapping[str, Any] | None) -> None:
        """Send what is buffered and the summary, then write the footer. The file is completed
        even if the worker failed on the last block; that error is raised afterwards."""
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
            self._send_pending(flush=False)
            if summary is not None:
                text = json.dumps(summary, indent=2, default=_json_default, allow_nan=True)
                rec.log("run/summary", rr.TextDocument(text, media_type="text/plain"), static=True)
        finally:
            rec.flush()
            rec.disconnect()
        if failure is not None:
            raise failure

    # ------------------------------------------------------------------ sending
    def _send_pending(self, *, flush: bool) -> None:
        """Send the buffered rows and events; ``flush`` also starts writing them to the file
        (without waiting). Unflushed sends reach the file as the writer thread gets to them."""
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
        if flush and (rows or events):
            rec.flush(timeout_sec=0)

    def _send_rows(self, rec: rr.RecordingStream, columns: Columns, k: Constants) -> None:
        """All entities of the buffered rows as chunks, handed over in one call."""
        times = _time_column(columns["t_ns"])
        chunks = [
            Chunk.from_columns(p.entity, [times], [scalar_column(panel_values(p, columns, k))])
            for p in PANELS
        ]
        xy = np.column_stack([columns["x_m"], columns["y_m"], np.zeros(len(columns["x_m"]))])
        chunks.append(Chunk.from_columns("world/robot", [times], [
            vector_column(rr.Transform3D.descriptor_translation(), xy),
            vector_column(rr.Transform3D.descriptor_quaternion(),
                          heading_quaternions(columns["heading_rad"])),
        ]))
        trail = self._trail_chunk(int(columns["t_ns"][-1]), xy)
        if trail is not None:
            chunks.append(trail)
        rec.send_chunks(chunks)

    def _trail_chunk(self, t_ns: int, xy: np.ndarray) -> Chunk | None:
        """One new trail segment at ``t_ns``: the last point already drawn, then the new ones."""
        segment = xy if self._trail_last is None else np.vstack([self._trail_last, xy])
        self._trail_last = xy[-1:].copy()
        if len(segment) < 2:
            return None
        return Chunk.from_columns("world/trail", [_time_column(np.array([t_ns]))],
                                  [strip_column(segment)])


def send_events(rec: rr.RecordingStream, events: Sequence[Event]) -> None:
    """Events as TextLog rows at their own times (level from ``event_severity``)."""
    t_ns = np.array([e.t_ns for e in events], dtype=np.int64)
    rec.send_columns(
        "events",
        indexes=[_time_column(t_ns)],
        columns=rr.TextLog.columns(
            text=[f"{e.kind}: {e.message}" for e in events],
            level=[event_severity(e.kind) for e in events],
        ),
    )


def log_static_scene(rec: rr.RecordingStream, info: RunInfo) -> None:
    """The fixed things: axes, target, the three circles, the robot body and heading, styling."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/target", rr.Points3D(
        [[hx, hy, 0.0]], radii=[0.025], colors=[_rgb(TARGET_RGB)], labels=["H"]), static=True)
    for name, key, symbol, color in (
        ("desired", "desired_m", "C_d", DESIRED_RGB),
        ("auxiliary", "auxiliary_m", "C_a", AUXILIARY_RGB),
        ("safety", "safety_m", "C_s", SAFETY_RGB),
    ):
        radius = float(g[key])
        rec.log(f"world/circles/{name}", rr.LineStrips3D(
            [circle_points((hx, hy), radius)], radii=[0.003], colors=[_rgb(color)],
            labels=[f"{symbol}  r = {radius:.3g} m"]), static=True)
    rec.log("world/trail", rr.LineStrips3D.from_fields(
        colors=[_rgb(TRAIL_RGB)], radii=[0.004]), static=True)  # the strips come per send
    body = float(g.get("body_radius_m", 0.07))
    rec.log("world/robot/body", rr.Cylinders3D(
        lengths=[BODY_HEIGHT_M], radii=[body], centers=[[0.0, 0.0, BODY_HEIGHT_M / 2]],
        colors=[_rgb(ROBOT_RGB)]), static=True)
    rec.log("world/robot/heading", rr.Arrows3D(
        vectors=[[body + HEADING_ARROW_M, 0.0, 0.0]], origins=[[0.0, 0.0, BODY_HEIGHT_M]],
        radii=[0.006], colors=[[255, 255, 255]]), static=True)
    for panel in PANELS:
        rec.log(panel.entity, rr.SeriesLines(
            names=[s.label for s in panel.series],
            colors=[_rgb(s.color) for s in panel.series],
            widths=[s.width for s in panel.series]), static=True)
    info_doc = {
        "name": info.name, "seed": info.seed, "duration_s": info.duration_s,
        "recording_id": info.recording_id, "geometry": dict(info.geometry),
        "scenario": dict(info.scenario),
    }
    rec.log("run/info", rr.TextDocument(
        json.dumps(info_doc, indent=2, default=_json_default), media_type="text/plain"),
        static=True)


def build_blueprint(info: RunInfo) -> rrb.Blueprint:
    """Top view of the arena with the trail and the events on the left, the panels on the right."""
    arena = rrb.Spatial3DView(
        name="Arena (top view)",
        origin="world",
        eye_controls=top_view_eye(info),
        time_ranges=rrb.VisibleTimeRange(
            TIMELINE,
            start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        ),
    )
    events = rrb.TextLogView(name="Events", origin="events")
    docs = rrb.Tabs(
        events,
        rrb.TextDocumentView(name="Summary", origin="run/summary"),
        rrb.TextDocumentView(name="Run info", origin="run/info"),
    )
    panels = [rrb.TimeSeriesView(name=p.title, origin=p.entity) for p in PANELS]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(arena, docs, row_shares=[3, 1]),
            rrb.Vertical(*panels),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=True,
    )


def top_view_eye(info: RunInfo) -> rrb.EyeControls3D:
    """A camera above the target looking straight down (+x right, +y up), framing the desired
    circle and the start position with a 30 % margin."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    extent = float(g["desired_m"])
    robot = info.scenario.get("robot", {})
    if "x_m" in robot and "y_m" in robot:
        extent = max(extent, math.hypot(float(robot["x_m"]) - hx, float(robot["y_m"]) - hy))
    height = 2.6 * extent + 0.5
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(hx, hy, height),
        look_target=(hx, hy, 0.0),
        eye_up=(0.0, 1.0, 0.0),
    )


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (set, tuple)):
        return list(value)
    return str(value)
