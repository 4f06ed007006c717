"""The arena of run.rrd: static target, circles with labels on their rims, robot body, heading.

Layout (``world`` is z-up, metres): ``world/target`` (H), ``world/circles/{desired,auxiliary,
safety}`` (line loops) with ``world/circles/labels`` (one labelled point on the top of each rim,
so the labels stand apart by the radii's differences and away from H), ``world/robot/{body,
heading}`` in the frame ``world/robot`` (its Transform3D comes per tick), ``world/trail`` (its
strips come per tick, see ``RerunSink``). Colours are mid-luminance so they read on the viewer's
dark and light themes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr

from twin.recording import (
    ARENA_TARGET_RGB,
    AUXILIARY_RGB,
    DESIRED_RGB,
    HEADING_RGB,
    RGB,
    ROBOT_BODY_RGB,
    SAFETY_RGB,
    TRAIL_RGB,
    event_severity,
)
from twin.recording.rerun_columns import circle_points, time_column
from twin.recording.rerun_panels import Panel
from twin.trace.columns import Event, RunInfo

BODY_HEIGHT_M = 0.05
HEADING_ARROW_M = 0.15
LABEL_ANGLE_RAD = math.pi / 2
"""Where on its rim each circle's label sits: the top (+y from H)."""

CIRCLES: tuple[tuple[str, str, str, RGB], ...] = (
    ("desired", "desired_m", "C_d", DESIRED_RGB),
    ("auxiliary", "auxiliary_m", "C_a", AUXILIARY_RGB),
    ("safety", "safety_m", "C_s", SAFETY_RGB),
)


@dataclass(frozen=True)
class Label:
    """A text drawn at a point of the arena: anchor (x, y) [m], text, colour."""

    x_m: float
    y_m: float
    text: str
    color: RGB


def circle_labels(info: RunInfo) -> tuple[Label, ...]:
    """The three circle labels ``C_d  r = 1 m`` ... at the tops of their rims."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    out = []
    for _name, key, symbol, color in CIRCLES:
        radius = float(g[key])
        out.append(Label(hx + radius * math.cos(LABEL_ANGLE_RAD),
                         hy + radius * math.sin(LABEL_ANGLE_RAD),
                         f"{symbol}  r = {radius:.3g} m", color))
    return tuple(out)


def label_box(label: Label, px_per_m: float, char_px: float = 7.0,
              height_px: float = 16.0) -> tuple[float, float, float, float]:
    """The label's text box (x0, y0, x1, y1) [m] as the viewer draws it, centred on its anchor,
    for a view scale ``px_per_m`` and a font ``char_px`` wide and ``height_px`` tall [px]."""
    half_w = 0.5 * len(label.text) * char_px / px_per_m
    half_h = 0.5 * height_px / px_per_m
    return (label.x_m - half_w, label.y_m - half_h, label.x_m + half_w, label.y_m + half_h)


def _rgb(color: RGB) -> list[int]:
    return list(color)


def log_static_scene(rec: rr.RecordingStream, info: RunInfo, panels: Sequence[Panel]) -> None:
    """The fixed things: axes, target, the circles and their labels, the robot body and heading,
    the trail's style, the series' names and colours, the run info document."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/target", rr.Points3D(
        [[hx, hy, 0.0]], radii=[0.03], colors=[_rgb(ARENA_TARGET_RGB)], labels=["H"]),
        static=True)
    for name, key, _symbol, color in CIRCLES:
        rec.log(f"world/circles/{name}", rr.LineStrips3D(
            [circle_points((hx, hy), float(g[key]))], radii=[0.004], colors=[_rgb(color)]),
            static=True)
    labels = circle_labels(info)
    rec.log("world/circles/labels", rr.Points3D(
        [[lb.x_m, lb.y_m, 0.0] for lb in labels], radii=[0.012] * len(labels),
        colors=[_rgb(lb.color) for lb in labels], labels=[lb.text for lb in labels],
        show_labels=True), static=True)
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
            widths=[s.width for s in panel.series]), static=True)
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


def info_document(info: RunInfo) -> dict[str, Any]:
    """Name, seed, duration, recording id, geometry, resolved scenario and law columns."""
    return {
        "name": info.name, "seed": info.seed, "duration_s": info.duration_s,
        "recording_id": info.recording_id, "geometry": dict(info.geometry),
        "scenario": dict(info.scenario),
        "law_columns": list(getattr(info, "law_columns", ()) or ()),
    }


def json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (set, tuple)):
        return list(value)
    return str(value)
