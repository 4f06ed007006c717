"""``run.mcap`` of a fleet (docs/fleet.md, "Recordings"): the message types of one robot's
run.mcap (``mcap_sink``), one set of topics per robot.

Channels (log and publish times: simulation time [ns]):

- ``/tf`` (``foxglove.FrameTransforms``): ``world`` -> ``<name>`` per tick of each robot (a
  moving H: ``world`` -> ``target`` at the first robot's ticks).
- ``/robots/<name>/metrics`` (``khepera_twin.Metrics``): the robot's trace columns,
  ``barrier_margin`` and its own law columns (its own schema when its law columns differ).
- ``/robots/<name>/scene`` (``foxglove.SceneUpdate``): its body and heading in ``<name>``, in its
  colour (``recording.robot_colour``); ``/robots/<name>/trail``: one LINE_STRIP per
  block; ``/robots/<name>/points`` (``foxglove.PointCloud``): its outline for rerun.
- ``/scene/arena``, ``/points/arena``: H and the circles once (``/scene/target_trail`` when H
  moves).
- ``/fleet/distances`` (``khepera_twin.FleetDistances``): per MoCap capture ``t_ns``, ``t_s``,
  ``min_distance_m`` and ``distance_<a>__<b>_m`` per pair [m].
- ``/events`` (``foxglove.Log``): every robot's events, the message led by the robot's name.

Metadata ``run_info`` (with ``robots``) at open and ``summary`` at close, JSON under ``json``.
Every block ends its chunk and flushes the file.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.writer import CompressionType

from twin.recording import robot_colour
from twin.recording.fleet_csv import fleet_columns, fleet_event
from twin.recording.json_values import json_default
from twin.recording.mcap_file import TOPIC_TARGET_TRAIL, TOPIC_TF, McapFile, trail_segment
from twin.recording.mcap_messages import (
    WORLD_FRAME,
    arena_cloud,
    arena_update,
    event_log,
    frame_transform_messages,
    robot_cloud,
    robot_update,
    trail_update,
)
from twin.recording.mcap_metrics import MetricsCodec
from twin.recording.target_track import TARGET_FRAME
from twin.trace.columns import PAIRS, RunInfo, TraceBlock, law_column

TOPIC_ARENA = "/scene/arena"
TOPIC_ARENA_POINTS = "/points/arena"
TOPIC_EVENTS = "/events"
TOPIC_DISTANCES = "/fleet/distances"
DISTANCES_MESSAGE = "khepera_twin.FleetDistances"


def robot_topic(name: str, leaf: str) -> str:
    """``/robots/<name>/<leaf>`` (leaf: metrics, scene, trail, points)."""
    return f"/robots/{name}/{leaf}"


def distances_class(columns: Sequence[str]) -> type:
    """``khepera_twin.FleetDistances``: ``t_ns`` sfixed64, then a double per column [s, m]."""
    kind = descriptor_pb2.FieldDescriptorProto
    file = descriptor_pb2.FileDescriptorProto(
        name="khepera_twin/FleetDistances.proto", package="khepera_twin", syntax="proto3")
    message = file.message_type.add(name="FleetDistances")
    for number, name in enumerate(columns, start=1):
        message.field.add(name=name, number=number, label=kind.LABEL_OPTIONAL,
                          type=kind.TYPE_SFIXED64 if name == "t_ns" else kind.TYPE_DOUBLE)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(DISTANCES_MESSAGE))


class FleetMcapSink(McapFile):
    """Streams a fleet's run into ``path`` (.mcap) (a TraceSink; see the module docstring)."""

    def __init__(self, path: str | Path, *,
                 compression: CompressionType = CompressionType.ZSTD,
                 background: bool = True) -> None:
        super().__init__(path, compression=compression, background=background)
        self._codecs: dict[str, MetricsCodec] = {}
        self._trail_last: dict[str, np.ndarray] = {}
        self._trail_count: dict[str, int] = {}
        self._first = ""
        self._distances: type | None = None
        self._distance_columns: tuple[str, ...] = ()

    def open(self, info: RunInfo) -> None:
        if len(info.robots) < 2:
            raise ValueError(f"RunInfo.robots = {info.robots!r}: a fleet has at least 2 robots")
        writer = self._start(info)
        self._first = info.robots[0]
        arena_frame = WORLD_FRAME if self._target is None else TARGET_FRAME
        self._distance_columns = fleet_columns(info.robots)
        self._distances = distances_class(self._distance_columns)
        for topic, cls in ((TOPIC_TF, FrameTransforms), (TOPIC_ARENA, SceneUpdate),
                           (TOPIC_ARENA_POINTS, PointCloud), (TOPIC_EVENTS, Log),
                           (TOPIC_DISTANCES, self._distances)):
            self._channels[topic] = self._register(topic, cls)
        if self._target is not None:
            self._channels[TOPIC_TARGET_TRAIL] = self._register(TOPIC_TARGET_TRAIL, SceneUpdate)
        for i, name in enumerate(info.robots):
            self._open_robot(info, name, robot_colour(i)[1])
        document = {"name": info.name, "seed": info.seed, "duration_s": info.duration_s,
                    "recording_id": info.recording_id, "geometry": dict(info.geometry),
                    "scenario": dict(info.scenario), "robots": list(info.robots)}
        writer.add_metadata("run_info", {"name": info.name,
                                         "json": json.dumps(document, default=json_default)})
        self._send(TOPIC_ARENA, 0, arena_update(info, arena_frame).SerializeToString())
        self._send(TOPIC_ARENA_POINTS, 0,
                   arena_cloud(info, frame_id=arena_frame).SerializeToString())
        self._take_blocks()

    def _open_robot(self, info: RunInfo, name: str, rgb: tuple[int, int, int]) -> None:
        codec = MetricsCodec(tuple(law_column(n) for n in info.robot_law_columns.get(name, ())))
        self._codecs[name] = codec
        self._trail_count[name] = 0
        for leaf, cls in (("metrics", codec.message_class), ("scene", SceneUpdate),
                          ("trail", SceneUpdate), ("points", PointCloud)):
            topic = robot_topic(name, leaf)
            self._channels[topic] = self._register(topic, cls)
        self._send(robot_topic(name, "scene"), 0,
                   robot_update(info, name, rgb).SerializeToString())
        self._send(robot_topic(name, "points"), 0,
                   robot_cloud(info, frame_id=name, rgb=rgb).SerializeToString())

    def _write_block(self, block: TraceBlock) -> None:
        assert self._writer is not None
        if block.stop > block.start:
            if block.robot == PAIRS:
                self._write_pairs(block.columns)
            elif block.robot in self._codecs:
                self._write_rows(block.robot, block.columns)
        for event in block.events:
            self._send(TOPIC_EVENTS, event.t_ns,
                       event_log(fleet_event(event, block.robot)).SerializeToString())
        self._writer.flush()

    # ----------------------------------------------------------------------------- helpers
    def _write_rows(self, name: str, columns: Mapping[str, np.ndarray]) -> None:
        """Per row the pose on ``/tf`` and a Metrics message, then the block's trail."""
        assert self._writer is not None
        add = self._writer.add_message
        tf, metrics = self._channels[TOPIC_TF], self._channels[robot_topic(name, "metrics")]
        t_ns = columns["t_ns"].tolist()
        for t, pose, row in zip(t_ns, frame_transform_messages(columns, name),
                                self._codecs[name].encode(columns, self._delta), strict=True):
            add(tf, t, pose, t)
            add(metrics, t, row, t)
        xy = np.column_stack([columns["x_m"], columns["y_m"]])
        segment, self._trail_last[name] = trail_segment(self._trail_last.get(name), xy)
        if len(segment) >= 2:
            index = self._trail_count[name]
            rgb = robot_colour(list(self._codecs).index(name))[1]
            update = trail_update(index, t_ns[-1], segment, f"{name}/trail", rgb)
            self._send(robot_topic(name, "trail"), t_ns[-1], update.SerializeToString())
            self._trail_count[name] = index + 1
        if name == self._first and self._target is not None:
            self._write_target(columns, t_ns, int(t_ns[-1]))

    def _write_pairs(self, columns: Mapping[str, np.ndarray]) -> None:
        """One ``FleetDistances`` message per capture instant."""
        assert self._distances is not None
        rows = [np.asarray(columns[c]).tolist() for c in self._distance_columns]
        for values in zip(*rows, strict=True):
            message = self._distances(**dict(zip(self._distance_columns, values, strict=True)))
            self._send(TOPIC_DISTANCES, values[0], message.SerializeToString())
