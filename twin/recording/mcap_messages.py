"""The Foxglove messages of run.mcap: poses, scene entities, point clouds and events.

Poses go one ``foxglove.FrameTransforms`` per tick (``frame_transform_messages``), so every
message's log time is its tick: a player (and rerun's ``message_log_time`` timeline) never shows
a pose ahead of the simulation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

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
from twin.trace.columns import Event, RunInfo
from twin.units import NS_PER_S

WORLD_FRAME = "world"
ROBOT_FRAME = "robot"
BODY_HEIGHT_M = 0.05
LOG_LEVELS: Mapping[str, int] = {"INFO": Log.INFO, "WARN": Log.WARNING, "ERROR": Log.ERROR}
CIRCLES: tuple[tuple[str, str, RGB], ...] = (
    ("desired_m", "C_d", DESIRED_RGB), ("auxiliary_m", "C_a", AUXILIARY_RGB),
    ("safety_m", "C_s", SAFETY_RGB),
)


def _color(rgb: Sequence[int], alpha: float = 1.0) -> Color:
    return Color(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=alpha)


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = x, y, z
    pose.orientation.w = 1.0
    return pose


def _set_time(message: Any, t_ns: int) -> None:
    message.timestamp.seconds, message.timestamp.nanos = divmod(int(t_ns), NS_PER_S)


def arena_update(info: RunInfo, frame_id: str = WORLD_FRAME) -> SceneUpdate:
    """Target sphere, the three circles as line loops, labels on the tops of their rims: in
    ``world`` about H, or (a moving target) locked to the frame ``frame_id`` about its origin."""
    g = info.geometry
    moving = frame_id != WORLD_FRAME
    hx, hy = (0.0, 0.0) if moving else (float(v) for v in g["target_xy"])
    entity = SceneEntity(frame_id=frame_id, id="arena", frame_locked=moving)
    entity.spheres.append(SpherePrimitive(
        pose=_pose(hx, hy), size=Vector3(x=0.05, y=0.05, z=0.05), color=_color(ARENA_TARGET_RGB)))
    entity.texts.append(TextPrimitive(pose=_pose(hx, hy, 0.05), billboard=True, font_size=14,
                                      scale_invariant=True, color=_color(ARENA_TARGET_RGB),
                                      text="H"))
    angle = np.linspace(0.0, 2 * math.pi, 180, endpoint=False)
    for key, symbol, rgb in CIRCLES:
        radius = float(g[key])
        points = [Point3(x=hx + radius * math.cos(a), y=hy + radius * math.sin(a)) for a in angle]
        entity.lines.append(LinePrimitive(type=LinePrimitive.LINE_LOOP, pose=_pose(),
                                          thickness=0.006, points=points, color=_color(rgb)))
        entity.texts.append(TextPrimitive(
            pose=_pose(hx, hy + radius), billboard=True, font_size=14, scale_invariant=True,
            color=_color(rgb), text=f"{symbol}  r = {radius:.3g} m"))
    return SceneUpdate(entities=[entity])


def robot_update(info: RunInfo, frame_id: str = ROBOT_FRAME,
                 rgb: RGB = ROBOT_BODY_RGB) -> SceneUpdate:
    """The body (cylinder, colour ``rgb``) and heading (arrow along +x), locked to the robot's
    frame ``frame_id`` (a fleet's robot: its name)."""
    radius = float(info.geometry.get("body_radius_m", 0.07))
    entity = SceneEntity(frame_id=frame_id, id=frame_id, frame_locked=True)
    entity.cylinders.append(CylinderPrimitive(
        pose=_pose(z=BODY_HEIGHT_M / 2), size=Vector3(x=2 * radius, y=2 * radius, z=BODY_HEIGHT_M),
        bottom_scale=1.0, top_scale=1.0, color=_color(rgb, 0.9)))
    entity.arrows.append(ArrowPrimitive(
        pose=_pose(z=BODY_HEIGHT_M), shaft_length=radius + 0.08, shaft_diameter=0.014,
        head_length=0.05, head_diameter=0.035, color=_color(HEADING_RGB)))
    return SceneUpdate(entities=[entity])


def trail_update(index: int, t_ns: int, xy: np.ndarray, prefix: str = "trail",
                 rgb: RGB = TRAIL_RGB) -> SceneUpdate:
    """Trail segment ``index``: a LINE_STRIP in ``world`` that stays (lifetime 0 = forever);
    ``prefix`` names the trail (``target_trail`` for a moving H's)."""
    entity = SceneEntity(frame_id=WORLD_FRAME, id=f"{prefix}/{index:06d}")
    _set_time(entity, t_ns)
    entity.lines.append(LinePrimitive(
        type=LinePrimitive.LINE_STRIP, pose=_pose(), thickness=0.005,
        points=[Point3(x=x, y=y) for x, y in xy.tolist()], color=_color(rgb)))
    return SceneUpdate(entities=[entity])


_CLOUD_FIELDS = (("x", 0, PackedElementField.FLOAT32), ("y", 4, PackedElementField.FLOAT32),
                 ("z", 8, PackedElementField.FLOAT32), ("red", 12, PackedElementField.UINT8),
                 ("green", 13, PackedElementField.UINT8), ("blue", 14, PackedElementField.UINT8),
                 ("alpha", 15, PackedElementField.UINT8))
_CLOUD_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgba", "u1", (4,))])


def point_cloud(frame_id: str, xyz: np.ndarray, rgb: Sequence[RGB]) -> PointCloud:
    """``foxglove.PointCloud`` of points (n, 3) [m] with one colour each (x, y, z float32,
    red, green, blue, alpha uint8): rerun converts it into Points3D, in the frame ``frame_id``."""
    records = np.zeros(len(xyz), dtype=_CLOUD_DTYPE)
    records["x"], records["y"], records["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    records["rgba"][:, :3] = np.asarray(rgb, dtype=np.uint8)
    records["rgba"][:, 3] = 255
    cloud = PointCloud(frame_id=frame_id, pose=_pose(), point_stride=_CLOUD_DTYPE.itemsize,
                       data=records.tobytes())
    for name, offset, kind in _CLOUD_FIELDS:
        cloud.fields.append(PackedElementField(name=name, offset=offset, type=kind))
    return cloud


def arena_cloud(info: RunInfo, spacing_m: float = 0.01,
                frame_id: str = WORLD_FRAME) -> PointCloud:
    """The target and the three circles as points about ``spacing_m`` apart, in ``world``
    (or about the origin of ``frame_id``, a moving target's frame): the arena in a form rerun
    displays (it does not convert ``SceneUpdate``)."""
    g = info.geometry
    hx, hy = (0.0, 0.0) if frame_id != WORLD_FRAME else (float(v) for v in g["target_xy"])
    xyz, rgb = [np.array([[hx, hy, 0.0]])], [ARENA_TARGET_RGB]
    for key, _symbol, color in CIRCLES:
        radius = float(g[key])
        count = max(12, round(2 * math.pi * radius / spacing_m))
        a = np.linspace(0.0, 2 * math.pi, count, endpoint=False)
        xyz.append(np.column_stack([hx + radius * np.cos(a), hy + radius * np.sin(a),
                                    np.zeros(count)]))
        rgb += [color] * count
    return point_cloud(frame_id, np.vstack(xyz), rgb)


def robot_cloud(info: RunInfo, count: int = 24, frame_id: str = ROBOT_FRAME,
                rgb: RGB = ROBOT_BODY_RGB) -> PointCloud:
    """The body's rim (colour ``rgb``) and a heading line as points in the robot's frame
    ``frame_id`` (moves with ``/tf`` in rerun)."""
    radius = float(info.geometry.get("body_radius_m", 0.07))
    a = np.linspace(0.0, 2 * math.pi, count, endpoint=False)
    rim = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(count, BODY_HEIGHT_M)])
    reach = np.linspace(0.0, radius + 0.12, 12)
    heading = np.column_stack([reach, np.zeros(12), np.full(12, BODY_HEIGHT_M)])
    return point_cloud(frame_id, np.vstack([rim, heading]),
                       [rgb] * count + [HEADING_RGB] * 12)


def frame_transforms(columns: Mapping[str, np.ndarray]) -> FrameTransforms:
    """``world`` -> ``robot`` at every row in one message (the protobuf reference)."""
    half = 0.5 * np.asarray(columns["heading_rad"], dtype=np.float64)
    message = FrameTransforms()
    for t, x, y, qz, qw in zip(columns["t_ns"].tolist(), columns["x_m"].tolist(),
                               columns["y_m"].tolist(), np.sin(half).tolist(),
                               np.cos(half).tolist(), strict=True):
        tf = message.transforms.add(parent_frame_id=WORLD_FRAME, child_frame_id=ROBOT_FRAME)
        tf.timestamp.seconds, tf.timestamp.nanos = divmod(t, NS_PER_S)
        tf.translation.x, tf.translation.y = x, y
        tf.rotation.z, tf.rotation.w = qz, qw
    return message


def target_transform_messages(t_ns: Sequence[int], hxy: np.ndarray,
                              frame_id: str) -> list[bytes]:
    """One serialised ``foxglove.FrameTransforms`` per row: ``world`` -> ``frame_id`` (a
    moving target's frame), translation (H_x, H_y, 0) [m] of ``hxy`` (n, 2), no rotation."""
    message = FrameTransforms()
    tf = message.transforms.add(parent_frame_id=WORLD_FRAME, child_frame_id=frame_id)
    tf.rotation.w = 1.0
    stamp, translation = tf.timestamp, tf.translation
    out = []
    for t, (x, y) in zip(t_ns, hxy.tolist(), strict=True):
        stamp.seconds, stamp.nanos = divmod(int(t), NS_PER_S)
        translation.x, translation.y = x, y
        out.append(message.SerializeToString())
    return out


def frame_transform_messages(columns: Mapping[str, np.ndarray],
                             frame_id: str = ROBOT_FRAME) -> list[bytes]:
    """One serialised ``foxglove.FrameTransforms`` per row, holding that row's transform
    ``world`` -> ``frame_id`` (``robot``; a fleet's robot: its name) stamped with its tick
    (translation (x, y, 0), rotation about +z).

    One message object is refilled and serialised per row (1.7 us a row, against 4 us for a
    new object each time)."""
    half = 0.5 * np.asarray(columns["heading_rad"], dtype=np.float64)
    message = FrameTransforms()
    tf = message.transforms.add(parent_frame_id=WORLD_FRAME, child_frame_id=frame_id)
    stamp, translation, rotation = tf.timestamp, tf.translation, tf.rotation
    serialise = message.SerializeToString
    out = []
    for t, x, y, qz, qw in zip(columns["t_ns"].tolist(), columns["x_m"].tolist(),
                               columns["y_m"].tolist(), np.sin(half).tolist(),
                               np.cos(half).tolist(), strict=True):
        stamp.seconds, stamp.nanos = divmod(t, NS_PER_S)
        translation.x, translation.y = x, y
        rotation.z, rotation.w = qz, qw
        out.append(serialise())
    return out


def event_log(event: Event) -> Log:
    """An event as ``foxglove.Log``: name = kind, message ``kind: message`` (rerun converts Log
    into TextLog and keeps only the message and level), level from ``event_severity``."""
    log = Log(level=LOG_LEVELS[event_severity(event.kind)],
              message=f"{event.kind}: {event.message}", name=event.kind, file="khepera_twin")
    _set_time(log, event.t_ns)
    return log

