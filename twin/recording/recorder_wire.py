"""What the run process and its recorder child share: the sink specs and the wire format.

Frames on the child's stdin: an 8-byte little-endian length (``HEADER``) and a pickle (protocol
5) of ``("open", info, specs)``, ``("write", packed_block)`` or ``("close", summary)``. A packed
block carries its columns as one byte string (``pack_block``), ten times cheaper to pickle than
a dict of arrays; its column layout travels only when it changes. No numpy at import: the child
starts draining its pipe before it loads anything heavy.
"""

from __future__ import annotations

import pickle
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from twin.errors import SinkSpecError

if TYPE_CHECKING:
    from twin.trace.columns import TraceBlock, TraceSink

SINK_KINDS = ("csv", "rerun", "mcap", "fleet_csv", "fleet_rerun", "fleet_mcap")
"""The fleet kinds (docs/fleet.md) write a fleet's files: ``fleet_csv`` a folder's
``robots/<name>/trace.csv`` and ``fleet.csv`` (``path`` is the run folder), ``fleet_rerun`` and
``fleet_mcap`` the one run.rrd and run.mcap of the whole fleet."""
ABANDONED = "the run process ended without closing the recording (killed?)"
PIPE_BYTES = 1 << 20
"""Requested capacity of the pipe to the child [bytes] (Linux caps it at pipe-max-size)."""
HEADER = struct.Struct("<Q")
PROTOCOL = 5


@dataclass(frozen=True)
class SinkSpec:
    """A sink the child builds: ``kind`` in ``SINK_KINDS`` and the file it writes."""

    kind: str
    path: Path

    def __post_init__(self) -> None:
        if self.kind not in SINK_KINDS:
            raise SinkSpecError("kind", self.kind, f"must be one of {', '.join(SINK_KINDS)}")
        object.__setattr__(self, "path", Path(self.path))

    def build(self) -> TraceSink:
        """The sink itself, writing in the caller's thread (imports its library here)."""
        if self.kind == "csv":
            from twin.recording.csv_sink import CsvSink

            return CsvSink(self.path, background=False)
        if self.kind == "rerun":
            from twin.recording.rerun_sink import RerunSink

            return RerunSink(self.path, background=False)
        if self.kind.startswith("fleet_"):
            from twin.recording.fleet_sinks import fleet_sink

            return fleet_sink(self.kind, self.path)
        from twin.recording.mcap_sink import McapSink

        return McapSink(self.path, background=False)


Layout = tuple[tuple[str, ...], tuple[str, ...]]
"""Column names and numpy dtype strings of a block, in order."""


def block_layout(block: TraceBlock) -> Layout:
    return tuple(block.columns), tuple(a.dtype.str for a in block.columns.values())


def pack_block(block: TraceBlock, layout: Layout | None) -> tuple:
    """A ``TraceBlock`` as (start, stop, layout, column bytes, events, robot). ``layout`` is
    sent only when it changes (``None`` otherwise): working out dtype strings costs more than
    the bytes themselves. ``robot``: ``TraceBlock.robot`` (a fleet's; "" for one robot)."""
    data = b"".join([a.tobytes() for a in block.columns.values()])
    return block.start, block.stop, layout, data, block.events, block.robot


def unpack_block(packed: tuple, layout: Layout) -> TraceBlock:
    """The ``TraceBlock`` of ``pack_block``: read-only columns over the received bytes (a
    5-tuple without the robot, as the child's own last block, is one robot's: "")."""
    import numpy as np

    from twin.trace.columns import TraceBlock

    start, stop, sent, data, events = packed[:5]
    robot = packed[5] if len(packed) > 5 else ""
    names, dtypes = sent or layout
    n, offset, columns = stop - start, 0, {}
    for name, dtype in zip(names, dtypes, strict=True):
        array = np.frombuffer(data, dtype=dtype, count=n, offset=offset)
        columns[name] = array
        offset += array.nbytes
    return TraceBlock(start, stop, columns, tuple(events), robot)


def frame(message: tuple) -> bytes:
    """One message on the wire: its pickle (protocol 5) behind an 8-byte little-endian length."""
    payload = pickle.dumps(message, protocol=PROTOCOL)
    return HEADER.pack(len(payload)) + payload
