"""Where the arena's circle labels go: off the robot's path, each on a leader line to its rim.

``place_labels`` chooses, on a grid over the top view as a 1280x720 window shows it, the anchor
whose text box (as rerun draws a point's label) keeps the most clearance from the robot's path,
from every circle's rim, from H and from the labels placed before it; ``send_labels`` stores
them with their leader lines. ``eye_height`` frames the top view (``rerun_blueprint``) and gives
the scale the boxes are measured at.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import rerun as rr

from twin.recording import AUXILIARY_RGB, DESIRED_RGB, RGB, SAFETY_RGB
from twin.recording.rerun_columns import circle_points
from twin.trace.columns import RunInfo

ARENA_VIEW_PX = (576.0, 405.0)
"""The arena view's size at a 1280x720 window [px]: 9/20 of its width (``build_blueprint``), the
height measured on screenshots."""
VISIBLE_HALF_HEIGHT_PER_EYE_HEIGHT = 0.514
"""Half the height of ground the top view shows per metre of camera height (its field of
view; 1.446 m at 2.81 m, measured: 140 px per metre at 1280x720)."""
CHAR_PX = 7.0
LABEL_HEIGHT_PX = 20.0
LABEL_GAP_PX = 3.0
"""rerun draws a point's label centred under it: its top 3 px below the point, 20 px tall,
7 px per character (measured on screenshots)."""
CLEARANCE_M = 0.3
"""Clearance sought between a label and the robot's path: body radius and heading arrow
(0.22 m) and a margin [m]."""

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


def label_texts(info: RunInfo) -> tuple[tuple[str, float, RGB], ...]:
    """(text, radius [m], colour) of each circle's label, ``C_d  r = 1 m`` ..."""
    g = info.geometry
    return tuple((f"{symbol}  r = {float(g[key]):.3g} m", float(g[key]), color)
                 for _name, key, symbol, color in CIRCLES)


def arena_px_per_m(info: RunInfo, path_xy: np.ndarray | None = None) -> float:
    """Scale of the stored top view at a 1280x720 window [px/m] (``eye_height``)."""
    height = eye_height(info, path_xy)
    return ARENA_VIEW_PX[1] / (2.0 * VISIBLE_HALF_HEIGHT_PER_EYE_HEIGHT * height)


def eye_height(info: RunInfo, path_xy: np.ndarray | None = None) -> float:
    """The top view's camera height [m]: twice the framed extent plus 0.25 m, the extent being
    the larger of r_d and the start range; with the robot's path ``path_xy`` (m, 2) [m], high
    enough that the whole path and the robot (0.12 m) fit in the 1280x720 view."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    extent = float(g["desired_m"])
    robot = info.scenario.get("robot", {})
    if "x_m" in robot and "y_m" in robot:
        extent = max(extent, math.hypot(float(robot["x_m"]) - hx, float(robot["y_m"]) - hy))
    height = 2.0 * extent + 0.25
    if path_xy is not None and len(path_xy):
        xy = np.asarray(path_xy, dtype=float)[:, :2]
        aspect = ARENA_VIEW_PX[0] / ARENA_VIEW_PX[1]
        need = max(float(np.abs(xy[:, 1] - hy).max()),
                   float(np.abs(xy[:, 0] - hx).max()) / aspect) + 0.12
        height = max(height, need / VISIBLE_HALF_HEIGHT_PER_EYE_HEIGHT)
    return height


def view_window(info: RunInfo, px_per_m: float) -> tuple[float, float, float, float]:
    """The ground the top view shows (x0, y0, x1, y1) [m]: centred on ``target_xy``, at the
    scale ``px_per_m`` [px/m] of a 1280x720 window."""
    hx, hy = (float(v) for v in info.geometry["target_xy"])
    half_w, half_h = 0.5 * ARENA_VIEW_PX[0] / px_per_m, 0.5 * ARENA_VIEW_PX[1] / px_per_m
    return hx - half_w, hy - half_h, hx + half_w, hy + half_h


def label_box(label: Label, px_per_m: float) -> tuple[float, float, float, float]:
    """The label's text box (x0, y0, x1, y1) [m] as the viewer draws it under its anchor point
    (``CHAR_PX``, ``LABEL_HEIGHT_PX``, ``LABEL_GAP_PX``), at a view scale ``px_per_m``."""
    half_w = 0.5 * (len(label.text) + 1) * CHAR_PX / px_per_m
    top = label.y_m - LABEL_GAP_PX / px_per_m
    return (label.x_m - half_w, top - LABEL_HEIGHT_PX / px_per_m, label.x_m + half_w, top)


PATH_CELL_M = 0.02
"""The path is kept as the set of 2 cm cells it visits for label placement: a label's clearance
is at most ``CLEARANCE_M``, so the cell size costs under 1.5 cm of it, and the work and memory
stay bounded by the arena, not by the run's length (a 600 s run's 6000 points took 1.9 s and
0.7 GB as 2560 boxes x 6000 points)."""


def _visited_cells(points: np.ndarray) -> np.ndarray:
    """The centres of the ``PATH_CELL_M`` cells the (p, 2) points fall in, each once [m]."""
    if len(points) == 0:
        return points
    cells = np.unique(np.round(points / PATH_CELL_M).astype(np.int64), axis=0)
    return cells * PATH_CELL_M


def _box_point_distance(box: np.ndarray, points: np.ndarray,
                        cap: float = math.inf) -> np.ndarray:
    """Least distance [m] from each of the (c, 4) boxes to the (p, 2) points: (c,), capped at
    ``cap`` [m]. A long path is looked up in a k-d tree from a 5 x 3 grid of points over each
    box (within a third of the box's size of the exact distance, under ``PATH_CELL_M`` for the
    labels' boxes), so it costs what the arena holds, not what the run drew."""
    if len(points) == 0:
        return np.full(len(box), np.inf)
    if not math.isfinite(cap) or len(points) <= 64:
        return _exact_box_point_distance(box, points)
    from scipy.spatial import cKDTree

    u = np.linspace(0.0, 1.0, 5)[None, :, None]
    v = np.linspace(0.0, 1.0, 3)[None, None, :]
    x = box[:, 0, None, None] + u * (box[:, 2] - box[:, 0])[:, None, None]
    y = box[:, 1, None, None] + v * (box[:, 3] - box[:, 1])[:, None, None]
    x, y = np.broadcast_arrays(x, y)
    samples = np.column_stack([x.ravel(), y.ravel()])
    distance, _ = cKDTree(points).query(samples, distance_upper_bound=cap)
    return np.minimum(distance.reshape(len(box), -1).min(axis=1), cap)


def _exact_box_point_distance(box: np.ndarray, points: np.ndarray) -> np.ndarray:
    px, py = points[None, :, 0], points[None, :, 1]
    dx = np.maximum(np.maximum(box[:, 0:1] - px, 0.0), px - box[:, 2:3])
    dy = np.maximum(np.maximum(box[:, 1:2] - py, 0.0), py - box[:, 3:4])
    return np.sqrt(dx * dx + dy * dy).min(axis=1)


def _box_circle_distance(box: np.ndarray, centre: tuple[float, float],
                         radius: float) -> np.ndarray:
    """Least distance [m] from each box to a circle's rim (0 where the rim crosses it)."""
    cx, cy = centre
    nx = np.clip(cx, box[:, 0], box[:, 2]) - cx
    ny = np.clip(cy, box[:, 1], box[:, 3]) - cy
    near = np.hypot(nx, ny)
    fx = np.maximum(np.abs(box[:, 0] - cx), np.abs(box[:, 2] - cx))
    fy = np.maximum(np.abs(box[:, 1] - cy), np.abs(box[:, 3] - cy))
    far = np.hypot(fx, fy)
    inside = (near <= radius) & (radius <= far)
    return np.where(inside, 0.0, np.minimum(np.abs(radius - near), np.abs(far - radius)))


def _predicted_path(info: RunInfo) -> np.ndarray:
    """Where the robot is expected before the run: the disc it starts in (every point of it
    within the start range, or r_d if larger, and 0.1 m more) as a cloud of points."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    radius = eye_height(info) / 2.0 - 0.125 + 0.1
    rings = [circle_points((hx, hy), r, 48)[:, :2] for r in np.linspace(0.0, radius, 12)]
    return np.concatenate(rings)


def place_labels(info: RunInfo, path_xy: np.ndarray | None = None,
                 px_per_m: float | None = None,
                 window: tuple[float, float, float, float] | None = None) -> tuple[Label, ...]:
    """The circles' labels, each anchored where its text box keeps the most clearance (up to
    ``CLEARANCE_M``) from the robot's path ``path_xy`` (m, 2) [m] (None: the disc it starts
    in, ``_predicted_path``), from every circle's rim, from H and from the labels placed
    before it, inside the top view at 1280x720 (or inside ``window`` (x0, y0, x1, y1) [m]);
    among equally clear places the one nearest its own circle (the shortest leader line)."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    scale = px_per_m or arena_px_per_m(info, path_xy)
    half_h = 0.5 * ARENA_VIEW_PX[1] / scale
    half_w = 0.5 * ARENA_VIEW_PX[0] / scale
    x0, y0, x1, y1 = window or (hx - half_w, hy - half_h, hx + half_w, hy + half_h)
    path = _predicted_path(info) if path_xy is None else np.asarray(path_xy, float)[:, :2]
    path = _visited_cells(path[np.isfinite(path).all(axis=1)])
    gx, gy = np.meshgrid(np.linspace(x0, x1, 64), np.linspace(y0, y1, 40))
    anchors = np.column_stack([gx.ravel(), gy.ravel()])
    taken: list[np.ndarray] = []
    out = []
    for text, radius, color in label_texts(info):
        boxes = np.array([label_box(Label(x, y, text, color), scale) for x, y in anchors])
        margin = 4.0 / scale  # keep the whole box 4 px inside the view
        inside = ((boxes[:, 0] > x0 + margin) & (boxes[:, 2] < x1 - margin)
                  & (boxes[:, 1] > y0 + margin) & (boxes[:, 3] < y1 - margin))
        clear = _box_point_distance(boxes, path, CLEARANCE_M)
        for _t, other_radius, _c in label_texts(info):
            clear = np.minimum(clear, _box_circle_distance(boxes, (hx, hy), other_radius) * 3)
        clear = np.minimum(clear, _box_point_distance(boxes, np.array([[hx, hy]])))
        for box in taken:
            clear = np.minimum(clear, _box_point_distance(boxes, _box_corners(box)) * 2)
        leader = np.abs(np.hypot(anchors[:, 0] - hx, anchors[:, 1] - hy) - radius)
        score = np.where(inside, np.floor(clear * 100.0 + 1e-9) - leader, -np.inf)
        best = int(np.argmax(score))
        out.append(Label(float(anchors[best, 0]), float(anchors[best, 1]), text, color))
        taken.append(boxes[best])
    return tuple(out)


def _box_corners(box: np.ndarray) -> np.ndarray:
    """A box's outline as points (its corners and edge midpoints) [m]."""
    x0, y0, x1, y1 = box
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    return np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1], [xm, y0], [xm, y1], [x0, ym],
                     [x1, ym]])


def circle_labels(info: RunInfo, path_xy: np.ndarray | None = None) -> tuple[Label, ...]:
    """The three circle labels ``C_d  r = 1 m`` ... (``place_labels``)."""
    return place_labels(info, path_xy)


def leader_end(label: Label, centre: tuple[float, float], radius: float) -> tuple[float, float]:
    """The point of the circle's rim nearest the label's anchor [m]."""
    cx, cy = centre
    angle = math.atan2(label.y_m - cy, label.x_m - cx)
    return cx + radius * math.cos(angle), cy + radius * math.sin(angle)


def send_labels(rec: rr.RecordingStream, info: RunInfo, path_xy: np.ndarray | None,
                px_per_m: float | None = None,
                window: tuple[float, float, float, float] | None = None) -> None:
    """The circles' labels and their leader lines, static, placed off ``path_xy`` (at the view
    scale ``px_per_m`` and inside ``window``, None: the view ``info`` and ``path_xy`` give;
    ``place_labels``)."""
    g = info.geometry
    centre = tuple(float(v) for v in g["target_xy"])
    labels = place_labels(info, path_xy, px_per_m, window)
    rec.log("world/circles/labels", rr.Points3D(
        [[lb.x_m, lb.y_m, 0.0] for lb in labels], radii=[0.012] * len(labels),
        colors=[list(lb.color) for lb in labels], labels=[lb.text for lb in labels],
        show_labels=True), static=True)
    strips = []
    for lb, (_text, radius, _color) in zip(labels, label_texts(info), strict=True):
        ex, ey = leader_end(lb, centre, radius)
        strips.append([[lb.x_m, lb.y_m, 0.0], [ex, ey, 0.0]])
    rec.log("world/circles/leaders", rr.LineStrips3D(
        strips, radii=[0.003] * len(strips), colors=[list(lb.color) for lb in labels]),
        static=True)
