"""``run.mcap``: the trace as MCAP with Foxglove's well-known protobuf schemas.

Channels (log and publish times are simulation times in integer nanoseconds):

- ``/tf`` (``foxglove.FrameTransforms``): ``world`` -> ``robot``, the true pose of every tick;
  one message per block, each transform stamped with its tick.
- ``/metrics`` (``khepera_twin.Metrics``): every trace column and ``barrier_margin``, per tick.
- ``/scene/arena`` (``foxglove.SceneUpdate``): target H, circles C_d, C_a, C_s (at t = 0).
- ``/scene/robot`` (``foxglove.SceneUpdate``): body cylinder and heading arrow in ``robot``.
- ``/scene/trail`` (``foxglove.SceneUpdate``): one new LINE_STRIP entity per block.
- ``/events`` (``foxglove.Log``): the run's events (``name`` = kind).

File metadata records ``run_info`` (at open) and ``summary`` (at close) hold JSON under ``json``.

The poses of a block travel in one ``FrameTransforms`` message logged at the block's first tick
(each transform carries its own tick time), so players hold the transforms they interpolate as
soon as the block starts; one message per tick would double the messages, and the pure-Python
MCAP writer costs about 5 us per message, most of this sink's time.

Protobuf, not JSON: rerun converts Foxglove *protobuf* messages into its own types (JSON channels
arrive as raw blobs), protobuf files are about half the size, and writing is faster. ``Metrics``
is a protobuf message built from ``trace.COLUMNS`` at import, its schema embedded in the file like
the Foxglove ones. Every block ends its chunk and flushes the file, so a crash loses at most the
block being written (``trace_writer.BLOCK_S``: 2 s of simulated time offline, 0.5 s in the lab).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from twin.recording import (
    AUXILIARY_RGB,
    DESIRED_RGB,
    ROBOT_RGB,
    SAFETY_RGB,
    TARGET_RGB,
    TRAIL_RGB,
    BlockOutlet,
    event_severity,
)
from twin.trace.columns import COLUMNS, Event, RunInfo, TraceBlock
from twin.units import NS_PER_S

WORLD_FRAME = "world"
ROBOT_FRAME = "robot"
TOPIC_TF = "/tf"
TOPIC_METRICS = "/metrics"
TOPIC_ARENA = "/scene/arena"
TOPIC_ROBOT = "/scene/robot"
TOPIC_TRAIL = "/scene/trail"
TOPIC_EVENTS = "/events"
BODY_HEIGHT_M = 0.05

LOG_LEVELS: Mapping[str, int] = {"INFO": Log.INFO, "WARN": Log.WARNING, "ERROR": Log.ERROR}


# ----------------------------------------------------------------------------- Metrics schema
_FIELD = descriptor_pb2.FieldDescriptorProto
_PROTO_TYPES = {"int64": _FIELD.TYPE_SFIXED64, "float64": _FIELD.TYPE_DOUBLE,
                "bool": _FIELD.TYPE_BOOL}
METRICS_FIELDS: tuple[tuple[str, str], ...] = (
    *((c.name, c.dtype) for c in COLUMNS),
    ("barrier_margin", "float64"),
)
"""(name, dtype) of each ``khepera_twin.Metrics`` field; field number = position + 1."""


def _metrics_class() -> type:
    """``khepera_twin.Metrics``: one proto3 field per trace column (double, sfixed64 for
    ``t_ns``, bool for flags) plus ``barrier_margin`` = delta^2 - eta^2."""
    file = descriptor_pb2.FileDescriptorProto(
        name="khepera_twin/Metrics.proto", package="khepera_twin", syntax="proto3"
    )
    message = file.message_type.add(name="Metrics")
    for number, (name, dtype) in enumerate(METRICS_FIELDS, start=1):
        message.field.add(name=name, number=number, type=_PROTO_TYPES[dtype],
                          label=_FIELD.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("khepera_twin.Metrics"))


Metrics = _metrics_class()


def _varint(value: int) -> bytes:
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _metrics_layout() -> tuple[np.dtype, dict[str, bytes]]:
    """A numpy record whose bytes are one serialised ``Metrics`` message.

    Every field is fixed-width on the wire (64-bit for double and sfixed64, a one-byte varint for
    bool), so a message is tag_1 value_1 tag_2 value_2 ... at fixed offsets, every field present.
    """
    names, formats, offsets, tags = [], [], [], {}
    offset = 0
    for number, (name, dtype) in enumerate(METRICS_FIELDS, start=1):
        wire_type = 0 if dtype == "bool" else 1
        tag = _varint(number << 3 | wire_type)
        tags[f"_tag{number}"] = tag
        value_format = "u1" if dtype == "bool" else ("<i8" if dtype == "int64" else "<f8")
        names += [f"_tag{number}", name]
        formats += [f"V{len(tag)}", value_format]
        offsets += [offset, offset + len(tag)]
        offset += len(tag) + np.dtype(value_format).itemsize
    layout = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": offset})
    return layout, tags


_METRICS_LAYOUT, _METRICS_TAGS = _metrics_layout()


def encode_metrics(columns: Mapping[str, np.ndarray], delta: float) -> list[bytes]:
    """Serialised ``Metrics`` messages, one per row, built column-wise (no per-row Python)."""
    n = len(columns["t_ns"])
    records = np.empty(n, dtype=_METRICS_LAYOUT)
    for tag_name, tag in _METRICS_TAGS.items():
        records[tag_name] = tag
    for name, _dtype in METRICS_FIELDS[:-1]:
        records[name] = columns[name]
    records["barrier_margin"] = delta**2 - np.asarray(columns["eta"], dtype=np.float64) ** 2
    raw, size = records.tobytes(), _METRICS_LAYOUT.itemsize
    return [raw[i:i + size] for i in range(0, n * size, size)]


# ----------------------------------------------------------------------------- Foxglove messages
def _color(rgb: Sequence[int], alpha: float = 1.0) -> Color:
    return Color(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=alpha)


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = x, y, z
    pose.orientation.w = 1.0
    return pose


def _set_time(message: Any, t_ns: int) -> None:
    message.timestamp.seconds, message.timestamp.nanos = divmod(int(t_ns), NS_PER_S)


def arena_update(info: RunInfo) -> SceneUpdate:
    """Target sphere, the three circles as line loops and their labels, in ``world``."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    entity = SceneEntity(frame_id=WORLD_FRAME, id="arena")
    entity.spheres.append(SpherePrimitive(
        pose=_pose(hx, hy), size=Vector3(x=0.05, y=0.05, z=0.05), color=_color(TARGET_RGB)))
    entity.texts.append(TextPrimitive(pose=_pose(hx, hy, 0.05), billboard=True, font_size=14,
                                      scale_invariant=True, color=_color(TARGET_RGB), text="H"))
    angle = np.linspace(0.0, 2 * math.pi, 180, endpoint=False)
    for key, symbol, rgb in (("desired_m", "C_d", DESIRED_RGB),
                             ("auxiliary_m", "C_a", AUXILIARY_RGB),
                             ("safety_m", "C_s", SAFETY_RGB)):
        radius = float(g[key])
        points = [Point3(x=hx + radius * math.cos(a), y=hy + radius * math.sin(a)) for a in angle]
        entity.lines.append(LinePrimitive(type=LinePrimitive.LINE_LOOP, pose=_pose(),
                                          thickness=0.006, points=points, color=_color(rgb)))
        entity.texts.append(TextPrimitive(
            pose=_pose(hx + radius * math.cos(math.pi / 4), hy + radius * math.sin(math.pi / 4)),
            billboard=True, font_size=14, scale_invariant=True, color=_color(rgb),
            text=f"{symbol}  r = {radius:.3g} m"))
    return SceneUpdate(entities=[entity])


def robot_update(info: RunInfo) -> SceneUpdate:
    """The body (cylinder) and heading (arrow along +x), locked to the ``robot`` frame."""
    radius = float(info.geometry.get("body_radius_m", 0.07))
    entity = SceneEntity(frame_id=ROBOT_FRAME, id="robot", frame_locked=True)
    entity.cylinders.append(CylinderPrimitive(
        pose=_pose(z=BODY_HEIGHT_M / 2), size=Vector3(x=2 * radius, y=2 * radius, z=BODY_HEIGHT_M),
        bottom_scale=1.0, top_scale=1.0, color=_color(ROBOT_RGB, 0.9)))
    entity.arrows.append(ArrowPrimitive(
        pose=_pose(z=BODY_HEIGHT_M), shaft_length=radius + 0.06, shaft_diameter=0.012,
        head_length=0.04, head_diameter=0.03, color=_color((255, 255, 255))))
    return SceneUpdate(entities=[entity])


def trail_update(index: int, t_ns: int, xy: np.ndarray) -> SceneUpdate:
    """Trail segment ``index``: a LINE_STRIP in ``world`` that stays (lifetime 0 = forever)."""
    entity = SceneEntity(frame_id=WORLD_FRAME, id=f"trail/{index:06d}")
    _set_time(entity, t_ns)
    entity.lines.append(LinePrimitive(
        type=LinePrimitive.LINE_STRIP, pose=_pose(), thickness=0.005,
        points=[Point3(x=x, y=y) for x, y in xy.tolist()], color=_color(TRAIL_RGB)))
    return SceneUpdate(entities=[entity])


def frame_transforms(columns: Mapping[str, np.ndarray]) -> FrameTransforms:
    """``world`` -> ``robot`` at every row: translation (x, y, 0), rotation about +z by psi."""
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


def event_log(event: Event) -> Log:
    """An event as ``foxglove.Log``: name = kind, level from ``event_severity``."""
    log = Log(level=LOG_LEVELS[event_severity(event.kind)], message=event.message, name=event.kind,
              file="khepera_twin")
    _set_time(log, event.t_ns)
    return log


# ----------------------------------------------------------------------------- the sink
class McapSink:
    """Streams a run into ``path`` (.mcap) with Foxglove protobuf schemas (a TraceSink).

    Args:
        path: the .mcap file to write.
        compression: chunk compression (zstd by default; Foxglove and rerun read both).
        background: write each block on a worker thread (``BlockWorker``) while the loop goes on
            with the next one; False writes in the caller's thread.
    """

    def __init__(self, path: str | Path, *,
                 compression: CompressionType = CompressionType.ZSTD,
                 background: bool = True) -> None:
        self.path = Path(path)
        self.compression = compression
        self.background = background
        self._outlet: BlockOutlet | None = None
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._delta = math.nan
        self._trail_last: np.ndarray | None = None
        self._trail_count = 0

    def open(self, info: RunInfo) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        writer = Writer(self._file, compression=self.compression)
        writer.start(profile="", library="khepera_twin")
        self._writer = writer
        self._delta = float(dict(info.scenario.get("controller", {})).get("delta", math.nan))
        for topic, message_class in ((TOPIC_TF, FrameTransforms), (TOPIC_METRICS, Metrics),
                                     (TOPIC_ARENA, SceneUpdate), (TOPIC_ROBOT, SceneUpdate),
                                     (TOPIC_TRAIL, SceneUpdate), (TOPIC_EVENTS, Log)):
            self._channels[topic] = self._register(topic, message_class)
        writer.add_metadata("run_info", {"name": info.name, "json": json.dumps(_info_doc(info))})
        self._send(TOPIC_ARENA, 0, arena_update(info).SerializeToString())
        self._send(TOPIC_ROBOT, 0, robot_update(info).SerializeToString())
        writer.flush()
        self._outlet = BlockOutlet(self._write_block, self.background, f"mcap-{self.path.name}")

    def write(self, block: TraceBlock) -> None:
        if self._writer is None or self._outlet is None:
            return
        self._outlet.put(block)

    def _write_block(self, block: TraceBlock) -> None:
        """The block's messages, then end the chunk, write it and flush the file."""
        assert self._writer is not None
        if block.stop > block.start:
            self._write_rows(block.columns)
        for event in block.events:
            self._send(TOPIC_EVENTS, event.t_ns, event_log(event).SerializeToString())
        self._writer.flush()

    def close(self, summary: Mapping[str, Any] | None) -> None:
        """Finish the block in flight, add the summary, write the summary section and footer.

        The file is finished and closed even if writing the last block failed; that error is
        raised afterwards."""
        writer, file = self._writer, self._file
        if writer is None or file is None:
            return
        failure: BaseException | None = None
        if self._outlet is not None:
            try:
                self._outlet.finish()
            except Exception as error:
                failure = error
            self._outlet = None
        self._writer = self._file = None
        try:
            if summary is not None:
                text = json.dumps(summary, default=_json_default)
                writer.add_metadata("summary", {"status": str(summary.get("status")),
                                                "json": text})
            writer.finish()
        finally:
            file.close()
        if failure is not None:
            raise failure

    # ----------------------------------------------------------------------------- helpers
    def _register(self, topic: str, message_class: Any) -> int:
        """A channel on ``topic``; each schema is registered once, with its descriptor set."""
        assert self._writer is not None
        name = message_class.DESCRIPTOR.full_name
        if name not in self._schemas:
            data = build_file_descriptor_set(message_class).SerializeToString()
            self._schemas[name] = self._writer.register_schema(name, SchemaEncoding.Protobuf, data)
        return self._writer.register_channel(topic, MessageEncoding.Protobuf, self._schemas[name])

    def _send(self, topic: str, t_ns: int, data: bytes) -> None:
        assert self._writer is not None
        self._writer.add_message(self._channels[topic], int(t_ns), data, int(t_ns))

    def _write_rows(self, columns: Mapping[str, np.ndarray]) -> None:
        """One Metrics message per row, the block's poses, then its trail segment."""
        assert self._writer is not None
        add, channel = self._writer.add_message, self._channels[TOPIC_METRICS]
        t_ns = columns["t_ns"].tolist()
        for t, metrics in zip(t_ns, encode_metrics(columns, self._delta), strict=True):
            add(channel, t, metrics, t)
        self._send(TOPIC_TF, t_ns[0], frame_transforms(columns).SerializeToString())
        xy = np.column_stack([columns["x_m"], columns["y_m"]])
        segment = xy if self._trail_last is None else np.vstack([self._trail_last, xy])
        self._trail_last = xy[-1:].copy()
        if len(segment) >= 2:
            update = trail_update(self._trail_count, t_ns[-1], segment)
            self._send(TOPIC_TRAIL, t_ns[-1], update.SerializeToString())
            self._trail_count += 1


def _info_doc(info: RunInfo) -> dict[str, Any]:
    return {"name": info.name, "seed": info.seed, "duration_s": info.duration_s,
            "recording_id": info.recording_id, "geometry": dict(info.geometry),
            "scenario": dict(info.scenario)}


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (set, tuple)):
        return list(value)
    return str(value)
