"""``run.mcap``: the trace as MCAP with Foxglove's well-known protobuf schemas.

Channels (log and publish times are simulation times in integer nanoseconds):

- ``/tf`` (``foxglove.FrameTransforms``): ``world`` -> ``robot``, the true pose; one message
  per tick, logged at its tick, holding that tick's transform.
- ``/metrics`` (``khepera_twin.Metrics``, ``mcap_metrics``): every trace column,
  ``barrier_margin`` and the law's own columns, one message per tick.
- ``/scene/arena`` (``foxglove.SceneUpdate``): target H, circles C_d, C_a, C_s (at t = 0).
- ``/scene/robot`` (``foxglove.SceneUpdate``): body cylinder and heading arrow in ``robot``.
- ``/scene/trail`` (``foxglove.SceneUpdate``): one new LINE_STRIP entity per block.
- ``/points/arena``, ``/points/robot`` (``foxglove.PointCloud``, at t = 0): the arena in
  ``world`` and the robot's outline and heading in ``robot``, for rerun, which converts point
  clouds (and ``/tf``) but not ``SceneUpdate``.
- ``/events`` (``foxglove.Log``): the run's events (``name`` = kind, message ``kind: text``).

A moving target (``target_track``) adds the frame ``target``: ``/tf`` carries, beside each
tick's ``world`` -> ``robot``, a message ``world`` -> ``target`` (translation H(t)); the arena
(``/scene/arena``, ``/points/arena``) is drawn about the origin of ``target`` (frame-locked), so
H and its circles move; ``/scene/target_trail`` holds H's trail as ``/scene/trail`` holds the
robot's. A still target gives exactly the channels and messages above.

File metadata records ``run_info`` (at open) and ``summary`` (at close) hold JSON under ``json``.

Protobuf, not JSON: rerun converts Foxglove *protobuf* messages into its own types (JSON channels
arrive as raw blobs), protobuf files are about half the size, and writing is faster. Every block
ends its chunk and flushes the file, so a crash loses at most the block being written
(``trace_writer.BLOCK_S``: 2 s of simulated time offline, 0.5 s in the lab).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.writer import CompressionType

from twin.recording.mcap_file import TOPIC_TARGET_TRAIL, TOPIC_TF, McapFile, trail_segment
from twin.recording.mcap_messages import (
    LOG_LEVELS,
    ROBOT_FRAME,
    WORLD_FRAME,
    arena_cloud,
    arena_update,
    event_log,
    frame_transform_messages,
    frame_transforms,
    robot_cloud,
    robot_update,
    trail_update,
)
from twin.recording.mcap_metrics import (
    METRICS_FIELDS,
    Metrics,
    MetricsCodec,
    encode_metrics,
    metrics_fields,
)
from twin.recording.target_track import TARGET_FRAME
from twin.trace.columns import RunInfo, TraceBlock, law_column

TOPIC_METRICS = "/metrics"
TOPIC_ARENA = "/scene/arena"
TOPIC_ROBOT = "/scene/robot"
TOPIC_TRAIL = "/scene/trail"
TOPIC_ARENA_POINTS = "/points/arena"
TOPIC_ROBOT_POINTS = "/points/robot"
TOPIC_EVENTS = "/events"

__all__ = [
    "LOG_LEVELS", "METRICS_FIELDS", "ROBOT_FRAME", "TOPIC_TF", "WORLD_FRAME", "McapSink",
    "Metrics", "arena_update", "encode_metrics", "event_log", "frame_transforms",
    "metrics_fields", "robot_update", "trail_update",
]  # fmt: skip


class McapSink(McapFile):
    """Streams a run into ``path`` (.mcap) with Foxglove protobuf schemas (a TraceSink; the
    arguments are ``McapFile``'s: path, compression, background)."""

    def __init__(self, path: str | Path, *,
                 compression: CompressionType = CompressionType.ZSTD,
                 background: bool = True) -> None:
        super().__init__(path, compression=compression, background=background)
        self._codec = MetricsCodec()
        self._trail_last: np.ndarray | None = None
        self._trail_count = 0

    def open(self, info: RunInfo) -> None:
        writer = self._start(info)
        self._codec = MetricsCodec(tuple(law_column(name) for name in info.law_columns))
        arena_frame = WORLD_FRAME if self._target is None else TARGET_FRAME
        topics = [
            (TOPIC_TF, FrameTransforms), (TOPIC_METRICS, self._codec.message_class),
            (TOPIC_ARENA, SceneUpdate), (TOPIC_ROBOT, SceneUpdate), (TOPIC_TRAIL, SceneUpdate),
            (TOPIC_ARENA_POINTS, PointCloud), (TOPIC_ROBOT_POINTS, PointCloud),
            (TOPIC_EVENTS, Log),
        ]
        if self._target is not None:
            topics.append((TOPIC_TARGET_TRAIL, SceneUpdate))
        for topic, message_class in topics:
            self._channels[topic] = self._register(topic, message_class)
        writer.add_metadata("run_info", {"name": info.name, "json": json.dumps(_info_doc(info))})
        self._send(TOPIC_ARENA, 0, arena_update(info, arena_frame).SerializeToString())
        self._send(TOPIC_ROBOT, 0, robot_update(info).SerializeToString())
        self._send(TOPIC_ARENA_POINTS, 0,
                   arena_cloud(info, frame_id=arena_frame).SerializeToString())
        self._send(TOPIC_ROBOT_POINTS, 0, robot_cloud(info).SerializeToString())
        self._take_blocks()

    def _write_block(self, block: TraceBlock) -> None:
        """The block's messages, then end the chunk, write it and flush the file."""
        assert self._writer is not None
        if block.stop > block.start:
            self._write_rows(block.columns)
        for event in block.events:
            self._send(TOPIC_EVENTS, event.t_ns, event_log(event).SerializeToString())
        self._writer.flush()

    # ----------------------------------------------------------------------------- helpers
    def _write_rows(self, columns: Mapping[str, np.ndarray]) -> None:
        """Per row a pose and a Metrics message at the row's tick, then the block's trail."""
        assert self._writer is not None
        add = self._writer.add_message
        tf, metrics = self._channels[TOPIC_TF], self._channels[TOPIC_METRICS]
        t_ns = columns["t_ns"].tolist()
        for t, pose, row in zip(t_ns, frame_transform_messages(columns),
                                self._codec.encode(columns, self._delta), strict=True):
            add(tf, t, pose, t)
            add(metrics, t, row, t)
        xy = np.column_stack([columns["x_m"], columns["y_m"]])
        segment, self._trail_last = trail_segment(self._trail_last, xy)
        if self._target is not None:
            self._write_target(columns, t_ns, self._trail_count)
        if len(segment) >= 2:
            update = trail_update(self._trail_count, t_ns[-1], segment)
            self._send(TOPIC_TRAIL, t_ns[-1], update.SerializeToString())
            self._trail_count += 1


def _info_doc(info: RunInfo) -> dict[str, Any]:
    return {"name": info.name, "seed": info.seed, "duration_s": info.duration_s,
            "recording_id": info.recording_id, "geometry": dict(info.geometry),
            "scenario": dict(info.scenario)}
