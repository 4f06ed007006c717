"""``run.rrd`` of a fleet: one recording, one entity tree per robot (``rerun_fleet_layout``).

Blocks arrive per robot (``TraceBlock.robot``), interleaved, each robot's in time order, and the
pair blocks (``PAIRS``). They are buffered and sent, as one robot's (``RerunSink``), once they
span ``flush_every_s`` of simulated time or ``flush_every_wall_s`` of wall time has passed; each
send is one ``send_chunks`` call of every entity's chunk. The blueprint is stored at open and
again at close with readable y ranges and the arena framing every robot's path; the circle
labels likewise placed off every path.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from rerun.chunk import Chunk

from twin.recording import ARENA_TARGET_RGB, HEADING_RGB, BlockOutlet, robot_colour
from twin.recording.fleet_csv import fleet_event
from twin.recording.rerun_columns import (
    EVENTS_SO_FAR,
    circle_points,
    heading_quaternions,
    scalar_column,
    segment_column,
    time_column,
    vector_column,
)
from twin.recording.rerun_fleet_layout import (
    CONTACT_RGB,
    DISTANCE_PANEL,
    DISTANCE_RGB,
    FleetPanel,
    fleet_blueprint,
    fleet_panels,
    fleet_ranges,
)
from twin.recording.rerun_labels import CIRCLES, send_labels
from twin.recording.rerun_panels import AGGREGATION, Constants
from twin.recording.rerun_scene import (
    BODY_HEIGHT_M,
    HEADING_ARROW_M,
    TARGET_TRAIL,
    EventsSoFar,
    info_document,
    json_default,
    send_events,
)
from twin.recording.rerun_sink import ABANDONED, APPLICATION_ID, CLOSE_FLUSH_TIMEOUT_S
from twin.recording.target_track import relative_info, run_target_path, target_xy_at
from twin.trace.columns import PAIRS, Event, RunInfo, TraceBlock


def robot_root(name: str) -> str:
    """``world/robots/<name>``: the robot's entity tree."""
    return f"world/robots/{name}"


def contact_distance(info: RunInfo) -> float:
    """The fleet's contact distance [m]: ``[fleet] contact_distance_m``, else two body radii."""
    fleet = dict(info.scenario.get("fleet", {}) or {})
    default = 2.0 * float(info.geometry.get("body_radius_m", 0.07))
    return float(fleet.get("contact_distance_m", default))


class FleetRerunSink:
    """Streams a fleet's run into ``path`` (.rrd) (a TraceSink; see the module docstring).

    Args:
        path: the .rrd file to write.
        flush_every_s: simulated time to buffer before a send [s]; 0 sends every block.
        flush_every_wall_s: wall time after which buffered rows are sent regardless [s].
        background: take the blocks on a worker thread (``BlockWorker``).
    """

    def __init__(self, path: str | Path, *, flush_every_s: float = 2.0,
                 flush_every_wall_s: float = 0.25, background: bool = True) -> None:
        self.path = Path(path)
        self.flush_every_ns = round(float(flush_every_s) * 1e9)
        self.flush_every_wall_s = float(flush_every_wall_s)
        self.background = background
        self._rec: rr.RecordingStream | None = None
        self._outlet: BlockOutlet | None = None
        self._info: RunInfo | None = None
        self._panels: tuple[FleetPanel, ...] = ()
        self._constants: Constants | None = None
        self._contact_m = 0.14
        self._pending: list[TraceBlock] = []
        self._sent_until_ns: int | None = None
        self._sent_wall_s = 0.0
        self._trail_last: dict[str, np.ndarray] = {}
        self._trail_points: list[np.ndarray] = []
        self._extents: dict[str, tuple[float, float]] = {}
        self._target: Any = None
        self._target_last: np.ndarray | None = None
        self._events = EventsSoFar()
        self._closed = False
        self._broken = False
        self._held: list[Event] = []
        self._robot_until: dict[str, int] = {}

    # ------------------------------------------------------------------ TraceSink
    def open(self, info: RunInfo) -> None:
        if len(info.robots) < 2:
            raise ValueError(f"RunInfo.robots = {info.robots!r}: a fleet has at least 2 robots")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._info = info
        self._panels = fleet_panels(info)
        self._constants = Constants.from_info(info)
        self._contact_m = contact_distance(info)
        path = run_target_path(info)
        self._target = path if path.moving else None
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=info.recording_id)
        rec.save(self.path, default_blueprint=fleet_blueprint(info, self._panels,
                                                              self._contact_m))
        rec.send_recording_name(info.name)
        self._rec = rec
        self._log_static(rec, info)
        rec.flush(timeout_sec=0)
        self._sent_wall_s = time.monotonic()
        self._outlet = BlockOutlet(self._accept, self.background, f"rerun-{self.path.name}")

    def write(self, block: TraceBlock) -> None:
        if self._rec is None or self._closed or self._outlet is None:
            return
        self._outlet.put(block)

    def close(self, summary: Mapping[str, Any] | None) -> None:
        """Send what is buffered, the final view and the summary, then flush and disconnect;
        an error of the worker's is raised after the file is completed."""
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
                self._send_buffered(final=True)
                self._send_final_view(rec)
            if summary is not None and not self._broken:  # last: its presence means closed
                text = json.dumps(summary, indent=2, default=json_default, allow_nan=True)
                rec.log("run/summary", rr.TextDocument(text, media_type="text/plain"), static=True)
        finally:
            self._finish_stream(rec)
        if failure is not None:
            raise failure

    def _finish_stream(self, rec: rr.RecordingStream) -> None:
        """Flush (bounded) and disconnect; a stream whose file writer stopped (a full disk) is
        kept in ``rerun_sink.ABANDONED`` instead (rerun would wait forever to disconnect it)."""
        if self._broken:
            return
        try:
            rec.flush(timeout_sec=CLOSE_FLUSH_TIMEOUT_S)
        except RuntimeError:
            self._abandon(rec)
            raise
        rec.disconnect()

    def _abandon(self, rec: rr.RecordingStream) -> None:
        self._broken = True
        if not any(kept is rec for kept in ABANDONED):
            ABANDONED.append(rec)

    # ------------------------------------------------------------------ static
    def _log_static(self, rec: rr.RecordingStream, info: RunInfo) -> None:
        """Arena once, each robot's body, heading and trail style, the series' styles, the
        events so far (empty) and the run info."""
        g = info.geometry
        hx, hy = (0.0, 0.0) if self._target else (float(v) for v in g["target_xy"])
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/target", rr.Points3D([[hx, hy, 0.0]], radii=[0.03],
                colors=[list(ARENA_TARGET_RGB)], labels=["H"]), static=True)
        for name, key, _symbol, color in CIRCLES:
            rec.log(f"world/circles/{name}", rr.LineStrips3D(
                [circle_points((hx, hy), float(g[key]))], radii=[0.004], colors=[list(color)]),
                static=True)
        send_labels(rec, relative_info(info) if self._target else info, None)
        if self._target is not None:
            rec.log(TARGET_TRAIL, rr.LineStrips3D.from_fields(
                colors=[list(ARENA_TARGET_RGB)], radii=[0.004]), static=True)
        body = float(g.get("body_radius_m", 0.07))
        for i, name in enumerate(info.robots):
            self._log_robot(rec, name, robot_colour(i)[1], body)
        self._log_series_styles(rec, info)
        rec.send_columns(EVENTS_SO_FAR, indexes=[time_column(np.zeros(1, dtype=np.int64))],
                         columns=rr.TextDocument.columns(text=[EventsSoFar.EMPTY]))
        document = {**info_document(info), "robots": list(info.robots),
                    "robot_law_columns": {k: list(v) for k, v in info.robot_law_columns.items()}}
        rec.log("run/info", rr.TextDocument(json.dumps(document, indent=2, default=json_default),
                                            media_type="text/plain"), static=True)

    @staticmethod
    def _log_robot(rec: rr.RecordingStream, name: str, rgb: tuple[int, int, int],
                   body: float) -> None:
        root = robot_root(name)
        rec.log(f"{root}/pose/body", rr.Cylinders3D(
            lengths=[BODY_HEIGHT_M], radii=[body], centers=[[0.0, 0.0, BODY_HEIGHT_M / 2]],
            colors=[list(rgb)], labels=[name], show_labels=True), static=True)
        rec.log(f"{root}/pose/heading", rr.Arrows3D(
            vectors=[[body + HEADING_ARROW_M, 0.0, 0.0]],
            origins=[[0.0, 0.0, BODY_HEIGHT_M + 0.005]], radii=[0.014],
            colors=[list(HEADING_RGB)]), static=True)
        rec.log(f"{root}/trail", rr.LineStrips3D.from_fields(colors=[list(rgb)], radii=[0.004]),
                static=True)

    def _log_series_styles(self, rec: rr.RecordingStream, info: RunInfo) -> None:
        for panel in self._panels:
            for i, name in enumerate(info.robots):
                rec.log(panel.robot_entity(name), rr.SeriesLines(
                    names=[name], colors=[list(robot_colour(i)[1])], widths=[1.5],
                    aggregation_policy=AGGREGATION), static=True)
            if panel.refs:
                rec.log(panel.refs_entity, rr.SeriesLines(
                    names=[r.label for r in panel.refs], colors=[list(r.color) for r in panel.refs],
                    widths=[1.0] * len(panel.refs), aggregation_policy=AGGREGATION), static=True)
        rec.log(f"plots/{DISTANCE_PANEL}/min", rr.SeriesLines(
            names=["least distance"], colors=[list(DISTANCE_RGB)], widths=[2.0],
            aggregation_policy=AGGREGATION), static=True)
        rec.log(f"plots/{DISTANCE_PANEL}/contact", rr.SeriesLines(
            names=["contact"], colors=[list(CONTACT_RGB)], widths=[1.0],
            aggregation_policy=AGGREGATION), static=True)

    # ------------------------------------------------------------------ buffering
    def _accept(self, block: TraceBlock) -> None:
        self._pending.append(block)
        if time.monotonic() - self._sent_wall_s >= self.flush_every_wall_s:
            self._send_buffered(flush=True)
        elif self._spans_enough(block):
            self._send_buffered()

    def _spans_enough(self, block: TraceBlock) -> bool:
        """Whether the buffered rows span flush_every_s (within 10 %)."""
        if block.stop <= block.start:
            return False
        last = int(block.columns["t_ns"][-1])
        if self._sent_until_ns is None:
            first = next(b for b in self._pending if b.stop > b.start)
            self._sent_until_ns = int(first.columns["t_ns"][0])
        return last - self._sent_until_ns >= 0.9 * self.flush_every_ns

    def _send_buffered(self, *, flush: bool = False, final: bool = False) -> None:
        """Send the buffered rows and the events due (``_release``; ``final``: every one); an
        error of rerun's (its file writer stopped) abandons the stream (``_finish_stream``)."""
        try:
            self._send_blocks(flush=flush, final=final)
        except RuntimeError:
            if self._rec is not None:
                self._abandon(self._rec)
            raise

    def _release(self, events: list[Event], final: bool) -> list[Event]:
        """The held events no robot can still precede, in time order: those at or before the
        last tick every robot has sent (a robot's events come with its rows, so none earlier
        can arrive later); all of them when ``final``. The events-so-far documents list the
        events in the order sent, so an event must not be sent before an earlier one."""
        held = sorted([*self._held, *events], key=lambda e: e.t_ns)
        if final:
            self._held = []
            return held
        robots = self._info.robots if self._info is not None else ()
        mark = min((self._robot_until.get(n, -1) for n in robots), default=-1)
        self._held = [e for e in held if e.t_ns > mark]
        return [e for e in held if e.t_ns <= mark]

    def _send_blocks(self, *, flush: bool, final: bool) -> None:
        blocks, self._pending = self._pending, []
        self._sent_wall_s = time.monotonic()
        rec, info = self._rec, self._info
        assert rec is not None and info is not None
        chunks: list[Chunk] = []
        for i, name in enumerate(info.robots):
            columns = _joined([b for b in blocks if b.robot == name])
            if columns is not None:
                chunks += self._robot_chunks(name, columns, first=i == 0)
        pairs = _joined([b for b in blocks if b.robot == PAIRS])
        if pairs is not None:
            chunks += self._pair_chunks(pairs)
        if chunks:
            rec.send_chunks(chunks)
        events = self._release([fleet_event(e, b.robot) for b in blocks for e in b.events],
                               final)
        if events:
            send_events(rec, events)
            self._events.send(rec, events)
        if flush and (chunks or events):
            rec.flush(timeout_sec=0)

    # ------------------------------------------------------------------ chunks
    def _robot_chunks(self, name: str, columns: Mapping[str, np.ndarray],
                      first: bool) -> list[Chunk]:
        """The robot's pose and trail, its series in every panel; the first robot's rows also
        carry the reference lines and a moving H."""
        assert self._constants is not None
        times = time_column(columns["t_ns"])
        self._sent_until_ns = max(self._sent_until_ns or 0, int(columns["t_ns"][-1]))
        self._robot_until[name] = int(columns["t_ns"][-1])
        xy = np.column_stack([columns["x_m"], columns["y_m"], np.zeros(len(columns["x_m"]))])
        self._trail_points.append(xy[::5, :2].copy())
        start = self._trail_last.get(name, xy[0])
        self._trail_last[name] = xy[-1].copy()
        root = robot_root(name)
        chunks = [
            Chunk.from_columns(f"{root}/pose", [times], [
                vector_column(rr.Transform3D.descriptor_translation(), xy),
                vector_column(rr.Transform3D.descriptor_quaternion(),
                              heading_quaternions(columns["heading_rad"]))]),
            Chunk.from_columns(f"{root}/trail", [times], [segment_column(start, xy)]),
        ]
        n = len(xy)
        for panel in self._panels:
            values = np.asarray(columns[panel.column], dtype=np.float64)
            self._track(panel.name, values)
            chunks.append(Chunk.from_columns(panel.robot_entity(name), [times],
                                             [scalar_column(values.reshape(n, 1))]))
            if first and panel.refs:
                refs = np.array([[r.value(self._constants) for r in panel.refs]] * n)
                self._track(panel.name, refs)
                chunks.append(Chunk.from_columns(panel.refs_entity, [times],
                                                 [scalar_column(refs)]))
        if first and self._target is not None:
            chunks += self._target_chunks(times, columns)
        return chunks

    def _pair_chunks(self, columns: Mapping[str, np.ndarray]) -> list[Chunk]:
        times = time_column(columns["t_ns"])
        distance = np.asarray(columns["min_distance_m"], dtype=np.float64)
        contact = np.full(len(distance), self._contact_m)
        self._track(DISTANCE_PANEL, distance)
        self._track(DISTANCE_PANEL, contact)
        return [
            Chunk.from_columns(f"plots/{DISTANCE_PANEL}/min", [times],
                               [scalar_column(distance.reshape(-1, 1))]),
            Chunk.from_columns(f"plots/{DISTANCE_PANEL}/contact", [times],
                               [scalar_column(contact.reshape(-1, 1))]),
        ]

    def _target_chunks(self, times: rr.TimeColumn,
                       columns: Mapping[str, np.ndarray]) -> list[Chunk]:
        """A moving H (from the first robot's rows): ``world/target`` and ``world/circles``
        translated to H(t), and H's trail."""
        hxy = target_xy_at(columns, self._target)
        h3 = np.column_stack([hxy, np.zeros(len(hxy))])
        start = h3[0] if self._target_last is None else self._target_last
        self._target_last = h3[-1].copy()
        translation = rr.Transform3D.descriptor_translation()
        return [
            Chunk.from_columns("world/target", [times], [vector_column(translation, h3)]),
            Chunk.from_columns("world/circles", [times], [vector_column(translation, h3)]),
            Chunk.from_columns(TARGET_TRAIL, [times], [segment_column(start, h3)]),
        ]

    def _track(self, panel: str, values: np.ndarray) -> None:
        finite = values[np.isfinite(values)]
        if finite.size == 0:
            return
        lo, hi = float(finite.min()), float(finite.max())
        old = self._extents.get(panel, (lo, hi))
        self._extents[panel] = (min(old[0], lo), max(old[1], hi))

    def _send_final_view(self, rec: rr.RecordingStream) -> None:
        """The blueprint again with readable y ranges and the arena framing every robot's path
        (and H's trail); the circle labels placed off every path (a still H)."""
        if self._info is None:
            return
        trail = np.concatenate(self._trail_points) if self._trail_points else None
        if self._target is None:
            send_labels(rec, self._info, trail)
        rec.send_blueprint(fleet_blueprint(self._info, self._panels, self._contact_m,
                                           fleet_ranges(self._extents), trail),
                           make_active=True, make_default=True)


def _joined(blocks: Sequence[TraceBlock]) -> dict[str, np.ndarray] | None:
    """The rows of ``blocks`` (one robot's, in time order) as one set of columns, or None."""
    rows = [b for b in blocks if b.stop > b.start]
    if not rows:
        return None
    return {k: np.concatenate([b.columns[k] for b in rows]) for k in rows[0].columns}
