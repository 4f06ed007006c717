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

import numpy as np
import rerun as rr
from rerun.chunk import Chunk

from twin.recording import ARENA_TARGET_RGB, HEADING_RGB, robot_colour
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
from twin.recording.rerun_stream import RerunStream
from twin.recording.target_track import relative_info, run_target_path
from twin.trace.columns import PAIRS, Event, RunInfo, TraceBlock


def robot_root(name: str) -> str:
    """``world/robots/<name>``: the robot's entity tree."""
    return f"world/robots/{name}"


def contact_distance(info: RunInfo) -> float:
    """The fleet's contact distance [m]: ``[fleet] contact_distance_m``, else two body radii."""
    fleet = dict(info.scenario.get("fleet", {}) or {})
    default = 2.0 * float(info.geometry.get("body_radius_m", 0.07))
    return float(fleet.get("contact_distance_m", default))


class FleetRerunSink(RerunStream):
    """Streams a fleet's run into ``path`` (.rrd) (a TraceSink; see the module docstring; the
    arguments are ``RerunStream``'s)."""

    def __init__(self, path: str | Path, *, flush_every_s: float = 2.0,
                 flush_every_wall_s: float = 0.25, background: bool = True) -> None:
        super().__init__(path, flush_every_s=flush_every_s,
                         flush_every_wall_s=flush_every_wall_s, background=background)
        self._info: RunInfo | None = None
        self._panels: tuple[FleetPanel, ...] = ()
        self._constants: Constants | None = None
        self._contact_m = 0.14
        self._trail_last: dict[str, np.ndarray] = {}
        self._events = EventsSoFar()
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
        rec = self._start(info.recording_id, info.name,
                          fleet_blueprint(info, self._panels, self._contact_m))
        self._log_static(rec, info)
        self._take_blocks(rec)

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

    def _track(self, panel: str, values: np.ndarray) -> None:
        finite = values[np.isfinite(values)]
        if finite.size == 0:
            return
        self._widen(panel, (float(finite.min()), float(finite.max())))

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
