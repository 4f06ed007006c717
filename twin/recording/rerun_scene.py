"""The arena of run.rrd: static target, circles with labelled leader lines, robot body, heading;
the events.

Layout (``world`` is z-up, metres): ``world/target`` (H), ``world/circles/{desired,auxiliary,
safety}`` (line loops) with ``world/circles/labels`` (one labelled point per circle, placed
where the robot does not drive, see ``rerun_labels.place_labels``) and
``world/circles/leaders`` (a line from each label to its circle's rim, in its colour),
``world/robot/{body, heading}`` in the frame ``world/robot`` (its Transform3D comes per
tick), ``world/trail`` (its strips come per tick, see ``RerunSink``). Colours are
mid-luminance so they read on the viewer's dark and light themes.

A moving target (``target_track``): ``world/target`` and ``world/circles`` are frames whose
Transform3D (translation H(t)) comes per tick, holding H and the circles drawn about the origin,
so the circles stay centred on the moving H; their labels are placed in H's frame, off the
robot's path relative to H, and move with them; ``world/target_trail`` is H's trail, drawn as
the robot's. A still target is drawn as described above, with no per-tick rows.

The labels are stored at open, away from the disc the robot starts in (a guess), and again at
close away from the whole trail (the viewer shows the last), so at every instant of the run no
part of the trail, the robot or a circle runs through a label. The 3D view draws no grid
(its lines crossed every label); the circles' labels give the scale.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

from twin.recording import (
    ARENA_TARGET_RGB,
    HEADING_RGB,
    RGB,
    ROBOT_BODY_RGB,
    TRAIL_RGB,
    event_severity,
)
from twin.recording.json_values import json_default
from twin.recording.rerun_columns import EVENTS_SO_FAR, circle_points, time_column
from twin.recording.rerun_labels import CIRCLES, send_labels
from twin.recording.rerun_panels import AGGREGATION, Panel
from twin.recording.target_track import relative_info, run_target_path
from twin.trace.columns import Event, RunInfo

TARGET_TRAIL = "world/target_trail"
"""H's trail when the target moves (two-point strips per tick, as ``world/trail``)."""
BODY_HEIGHT_M = 0.05
HEADING_ARROW_M = 0.15
def _rgb(color: RGB) -> list[int]:
    return list(color)


def log_static_scene(rec: rr.RecordingStream, info: RunInfo, panels: Sequence[Panel]) -> None:
    """The fixed things: axes, target, the circles and their labels, the robot body and heading,
    the trail's style, the series' names and colours, the run info document."""
    g = info.geometry
    moving = run_target_path(info).moving
    hx, hy = (0.0, 0.0) if moving else (float(v) for v in g["target_xy"])
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/target", rr.Points3D(
        [[hx, hy, 0.0]], radii=[0.03], colors=[_rgb(ARENA_TARGET_RGB)], labels=["H"]),
        static=True)
    for name, key, _symbol, color in CIRCLES:
        rec.log(f"world/circles/{name}", rr.LineStrips3D(
            [circle_points((hx, hy), float(g[key]))], radii=[0.004], colors=[_rgb(color)]),
            static=True)
    send_labels(rec, relative_info(info) if moving else info, None)
    if moving:
        rec.log(TARGET_TRAIL, rr.LineStrips3D.from_fields(
            colors=[_rgb(ARENA_TARGET_RGB)], radii=[0.004]), static=True)
    rec.log("world/trail", rr.LineStrips3D.from_fields(
        colors=[_rgb(TRAIL_RGB)], radii=[0.004]), static=True)  # the strips come per tick
    body = float(g.get("body_radius_m", 0.07))
    rec.log("world/robot/body", rr.Cylinders3D(
        lengths=[BODY_HEIGHT_M], radii=[body], centers=[[0.0, 0.0, BODY_HEIGHT_M / 2]],
        colors=[_rgb(ROBOT_BODY_RGB)]), static=True)
    rec.log("world/robot/heading", rr.Arrows3D(
        vectors=[[body + HEADING_ARROW_M, 0.0, 0.0]], origins=[[0.0, 0.0, BODY_HEIGHT_M + 0.005]],
        radii=[0.014], colors=[_rgb(HEADING_RGB)]), static=True)
    for panel in panels:
        rec.log(panel.entity, rr.SeriesLines(
            names=[s.label for s in panel.series],
            colors=[[*s.color, s.alpha] for s in panel.series],
            widths=[s.width for s in panel.series],
            aggregation_policy=AGGREGATION), static=True)
    rec.send_columns(EVENTS_SO_FAR, indexes=[time_column(np.zeros(1, dtype=np.int64))],
                     columns=rr.TextDocument.columns(text=[EventsSoFar.EMPTY]))
    rec.log("run/info", rr.TextDocument(
        json.dumps(info_document(info), indent=2, default=json_default), media_type="text/plain"),
        static=True)


def event_text(event: Event) -> str:
    """``  9.399 s  aux_entry: entered C_a at r = 0.6982 m``: the time leads the text, since the
    viewer's time column is too narrow to read (``readback`` strips it again)."""
    return f"{event.t_ns / 1e9:8.3f} s  {event.kind}: {event.message}"


def send_events(rec: rr.RecordingStream, events: Sequence[Event]) -> None:
    """Events as TextLog rows at their own times (level from ``event_severity``)."""
    t_ns = np.array([e.t_ns for e in events], dtype=np.int64)
    rec.send_columns(
        "events",
        indexes=[time_column(t_ns)],
        columns=rr.TextLog.columns(
            text=[event_text(e) for e in events],
            level=[event_severity(e.kind) for e in events],
        ),
    )


class EventsSoFar:
    """The ``events_so_far`` documents: at each event's time, the events up to then, newest
    last, at most ``SHOWN`` of them (the panel's height) after a line counting the earlier ones.
    Stateful: it remembers the events already sent."""

    SHOWN = 9
    EMPTY = "no event yet"

    def __init__(self) -> None:
        self._lines: list[str] = []

    def document(self) -> str:
        """The text shown after the events so far."""
        earlier = len(self._lines) - self.SHOWN
        head = [f"... {earlier} earlier (tab All events)"] if earlier > 0 else []
        return "\n".join(head + self._lines[-self.SHOWN:])

    def send(self, rec: rr.RecordingStream, events: Sequence[Event]) -> None:
        """One document per event, at its time (events of one tick: one document each, the
        last of which holds them all)."""
        texts = []
        for event in events:
            self._lines.append(f"{event_severity(event.kind):5s} {event_text(event).strip()}")
            texts.append(self.document())
        t_ns = np.array([e.t_ns for e in events], dtype=np.int64)
        rec.send_columns(EVENTS_SO_FAR, indexes=[time_column(t_ns)],
                         columns=rr.TextDocument.columns(text=texts))


def info_document(info: RunInfo) -> dict[str, Any]:
    """Name, seed, duration, recording id, geometry, resolved scenario and law columns."""
    return {
        "name": info.name, "seed": info.seed, "duration_s": info.duration_s,
        "recording_id": info.recording_id, "geometry": dict(info.geometry),
        "scenario": dict(info.scenario),
        "law_columns": list(getattr(info, "law_columns", ()) or ()),
    }
