"""Read run.mcap back record by record (``mcap`` stream reader, ``mcap_protobuf`` decoders
built from the schemas embedded in the file), also when its writer was killed: reading stops
quietly where the data breaks off.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import RecordingError
from twin.recording.readback_reports import ChannelInfo, McapReport, RecordedEvent


def _mcap_records(path: Path) -> Iterator[Any]:
    """Every record of an MCAP file, each chunk followed by the records inside it, ending quietly
    where the data breaks off; the last item is an ``Exception`` if it did."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk

    with path.open("rb") as file:
        records = StreamReader(file, emit_chunks=True).records
        while True:
            try:
                record = next(records)
                inner = breakup_chunk(record) if isinstance(record, Chunk) else ()
            except StopIteration:
                return
            except Exception as error:  # a cut record: McapError, zstd, struct or CRC errors
                yield error
                return
            yield record
            yield from inner


def iter_mcap_messages(
    path: str | Path, topics: tuple[str, ...] | None = None
) -> Iterator[tuple[str, int, Any]]:
    """(topic, log_time [ns], decoded message) for every complete message of an .mcap, decoded
    with ``mcap_protobuf`` from the schema embedded in the file (works on truncated files)."""
    from mcap.records import Channel, Message, Schema
    from mcap_protobuf.decoder import DecoderFactory

    factory = DecoderFactory()
    schemas: dict[int, Any] = {}
    channels: dict[int, tuple[str, Callable[[bytes], Any] | None]] = {}
    for record in _mcap_records(Path(path)):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            schema = schemas.get(record.schema_id)
            decoder = factory.decoder_for(record.message_encoding, schema) if schema else None
            channels[record.id] = (record.topic, decoder)
        elif isinstance(record, Message):
            topic, decoder = channels[record.channel_id]
            if (topics is None or topic in topics) and decoder is not None:
                yield topic, record.log_time, decoder(record.data)


def read_mcap(path: str | Path) -> McapReport:
    """Channels with their schemas, message counts and spans, events and metadata of an .mcap."""
    from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema

    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    schemas: dict[int, str] = {}
    channels: dict[int, ChannelInfo] = {}
    metadata: dict[str, Mapping[str, str]] = {}
    footer, error, chunks = False, None, 0
    for record in _mcap_records(path):
        if isinstance(record, Exception):
            error = f"{type(record).__name__}: {record}"
        elif isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels.setdefault(record.id, ChannelInfo(
                record.topic, schemas.get(record.schema_id, ""), record.message_encoding))
        elif isinstance(record, Message):
            c = channels[record.channel_id]
            t = record.log_time
            channels[record.channel_id] = ChannelInfo(
                c.topic, c.schema, c.encoding, c.messages + 1,
                t if c.first_ns is None else min(c.first_ns, t),
                t if c.last_ns is None else max(c.last_ns, t))
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Chunk):
            chunks += 1
        elif isinstance(record, Footer):
            footer = True
    events = tuple(
        RecordedEvent(t, log.name, _LOG_LEVEL_NAMES.get(log.level, "INFO"),
                      log.message.removeprefix(f"{log.name}: "))
        for _topic, t, log in iter_mcap_messages(path, ("/events",))
    )
    return McapReport(
        path=path, size_bytes=path.stat().st_size, truncated=not footer or error is not None,
        chunks=chunks, channels={c.topic: c for c in channels.values()},
        events=tuple(sorted(events, key=lambda e: e.t_ns)), metadata=metadata, error=error,
    )


_LOG_LEVEL_NAMES = {1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "FATAL"}


_DTYPES = {1: "float64", 16: "int64", 8: "bool"}  # FieldDescriptor.TYPE_DOUBLE, SFIXED64, BOOL


def mcap_metrics(path: str | Path) -> dict[str, np.ndarray]:
    """The ``/metrics`` channel as columns, one entry per field of the file's own Metrics
    schema (trace columns, ``barrier_margin``, law columns), in time order."""
    messages = [m for _t, _time, m in iter_mcap_messages(path, ("/metrics",))]
    if not messages:
        return {}
    out = {}
    for f in messages[0].DESCRIPTOR.fields:
        out[f.name] = np.array([getattr(m, f.name) for m in messages],
                               dtype=_DTYPES.get(f.type, "float64"))
    order = np.argsort(out["t_ns"], kind="stable")
    return {k: v[order] for k, v in out.items()}
