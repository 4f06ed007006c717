"""What one robot's and a fleet's ``run.mcap`` writers share (``mcap_sink``, ``mcap_fleet``).

``McapFile`` holds the writer's lifecycle: open the file and start the MCAP ``Writer``, register
protobuf channels (a schema once per distinct descriptor set), add messages at simulation times
[ns], take blocks through a ``BlockOutlet``, and close with the ``summary`` metadata (the file is
finished even when the last block failed; that error is raised afterwards). A subclass writes
its channels at open and implements ``_write_block``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from twin.recording import ARENA_TARGET_RGB, BlockOutlet
from twin.recording.json_values import json_default
from twin.recording.mcap_messages import target_transform_messages, trail_update
from twin.recording.target_track import TARGET_FRAME, run_target_path, target_xy_at
from twin.trace.columns import RunInfo, TraceBlock

TOPIC_TF = "/tf"
TOPIC_TARGET_TRAIL = "/scene/target_trail"

__all__ = ["TOPIC_TARGET_TRAIL", "TOPIC_TF", "McapFile", "trail_segment"]


def trail_segment(last: np.ndarray | None, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The block's trail ``xy`` [m] led by the previous block's last point (when there is one),
    and the point that leads the next block's: ``(segment, xy[-1:])``."""
    segment = xy if last is None else np.vstack([last, xy])
    return segment, xy[-1:].copy()


class McapFile:
    """The lifecycle of a run.mcap writer (a TraceSink once a subclass writes its blocks).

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
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._delta = math.nan
        self._target: Any = None
        self._target_last: np.ndarray | None = None

    def _start(self, info: RunInfo) -> Writer:
        """Create the file, start the writer; read the controller's delta [m] and a moving H."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        writer = Writer(self._file, compression=self.compression)
        writer.start(profile="", library="khepera_twin")
        self._writer = writer
        self._delta = float(dict(info.scenario.get("controller", {})).get("delta", math.nan))
        path = run_target_path(info)
        self._target = path if path.moving else None
        return writer

    def _take_blocks(self) -> None:
        """Flush what open wrote and start taking blocks (``_write_block``)."""
        assert self._writer is not None
        self._writer.flush()
        self._outlet = BlockOutlet(self._write_block, self.background, f"mcap-{self.path.name}")

    def write(self, block: TraceBlock) -> None:
        if self._writer is None or self._outlet is None:
            return
        self._outlet.put(block)

    def _write_block(self, block: TraceBlock) -> None:
        raise NotImplementedError(f"{type(self).__name__}._write_block")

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
                text = json.dumps(summary, default=json_default)
                writer.add_metadata("summary", {"status": str(summary.get("status")),
                                                "json": text})
            writer.finish()
        finally:
            file.close()
        if failure is not None:
            raise failure

    def _register(self, topic: str, message_class: Any) -> int:
        """A channel on ``topic``; a schema is registered once per distinct descriptor set (two
        message classes of one name that differ, such as two fleet robots' Metrics, get two)."""
        assert self._writer is not None
        name = message_class.DESCRIPTOR.full_name
        data = build_file_descriptor_set(message_class).SerializeToString()
        if (name, data) not in self._schemas:
            self._schemas[name, data] = self._writer.register_schema(
                name, SchemaEncoding.Protobuf, data)
        return self._writer.register_channel(topic, MessageEncoding.Protobuf,
                                             self._schemas[name, data])

    def _send(self, topic: str, t_ns: int, data: bytes) -> None:
        assert self._writer is not None
        self._writer.add_message(self._channels[topic], int(t_ns), data, int(t_ns))

    def _write_target(self, columns: Mapping[str, np.ndarray], t_ns: list[int],
                      trail_id: int) -> None:
        """A moving H: ``world`` -> ``target`` per row on ``/tf``, and the block's H trail as
        LINE_STRIP entity ``trail_id``."""
        assert self._writer is not None
        add, tf = self._writer.add_message, self._channels[TOPIC_TF]
        hxy = target_xy_at(columns, self._target)
        for t, pose in zip(t_ns, target_transform_messages(t_ns, hxy, TARGET_FRAME),
                           strict=True):
            add(tf, t, pose, t)
        segment, self._target_last = trail_segment(self._target_last, hxy)
        if len(segment) >= 2:
            update = trail_update(trail_id, t_ns[-1], segment, "target_trail", ARENA_TARGET_RGB)
            self._send(TOPIC_TARGET_TRAIL, t_ns[-1], update.SerializeToString())
