"""``khepera_twin.Metrics``: every trace column of a tick as one protobuf message, built fast.

The message has one proto3 field per trace column (in ``trace.COLUMNS`` order: double,
sfixed64 for ``t_ns``, bool for flags), then ``barrier_margin`` = delta^2 - eta^2, then one
double per column of the researcher's law (``RunInfo.law_columns``, names such as ``law_...``),
so a run's law diagnostics are plain fields of ``/metrics`` (``/metrics.law_...`` in Foxglove).
Field number = position + 1; the schema is embedded in the file like the Foxglove ones.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from twin.trace.columns import COLUMNS

MESSAGE_NAME = "khepera_twin.Metrics"
_FIELD = descriptor_pb2.FieldDescriptorProto
_PROTO_TYPES = {"int64": _FIELD.TYPE_SFIXED64, "float64": _FIELD.TYPE_DOUBLE,
                "bool": _FIELD.TYPE_BOOL}

METRICS_FIELDS: tuple[tuple[str, str], ...] = (
    *((c.name, c.dtype) for c in COLUMNS),
    ("barrier_margin", "float64"),
)
"""(name, dtype) of each field of a run without law columns; field number = position + 1."""


def metrics_fields(law_columns: Sequence[str] = ()) -> tuple[tuple[str, str], ...]:
    """The fields of a run's Metrics: ``METRICS_FIELDS`` then one double per law column."""
    return METRICS_FIELDS + tuple((name, "float64") for name in law_columns)


def metrics_class(fields: Sequence[tuple[str, str]] = METRICS_FIELDS) -> type:
    """The protobuf message class for ``fields`` (a fresh descriptor pool per schema)."""
    file = descriptor_pb2.FileDescriptorProto(
        name="khepera_twin/Metrics.proto", package="khepera_twin", syntax="proto3"
    )
    message = file.message_type.add(name="Metrics")
    for number, (name, dtype) in enumerate(fields, start=1):
        message.field.add(name=name, number=number, type=_PROTO_TYPES[dtype],
                          label=_FIELD.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(MESSAGE_NAME))


Metrics = metrics_class()


def varint(value: int) -> bytes:
    """A non-negative integer as a protobuf base-128 varint."""
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


class MetricsCodec:
    """Serialises rows of trace columns into Metrics messages column-wise (no per-row Python).

    Every field is fixed-width on the wire (64-bit for double and sfixed64, a one-byte varint
    for bool), so a message is tag_1 value_1 tag_2 value_2 ... at fixed offsets, every field
    present: one numpy record per row whose bytes are the message.
    """

    def __init__(self, law_columns: Sequence[str] = ()) -> None:
        self.fields = metrics_fields(law_columns)
        self.message_class = Metrics if not law_columns else metrics_class(self.fields)
        names, formats, offsets, tags = [], [], [], {}
        offset = 0
        for number, (name, dtype) in enumerate(self.fields, start=1):
            tag = varint(number << 3 | (0 if dtype == "bool" else 1))
            tags[f"_tag{number}"] = tag
            value_format = "u1" if dtype == "bool" else ("<i8" if dtype == "int64" else "<f8")
            names += [f"_tag{number}", name]
            formats += [f"V{len(tag)}", value_format]
            offsets += [offset, offset + len(tag)]
            offset += len(tag) + np.dtype(value_format).itemsize
        self.layout = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                                "itemsize": offset})
        self._tags = tags

    def encode(self, columns: Mapping[str, np.ndarray], delta: float) -> list[bytes]:
        """Serialised messages, one per row (``barrier_margin`` from ``eta`` and ``delta``)."""
        n = len(columns["t_ns"])
        records = np.empty(n, dtype=self.layout)
        for tag_name, tag in self._tags.items():
            records[tag_name] = tag
        for name, _dtype in self.fields:
            if name != "barrier_margin":
                records[name] = columns[name]
        records["barrier_margin"] = delta**2 - np.asarray(columns["eta"], dtype=np.float64) ** 2
        raw, size = records.tobytes(), self.layout.itemsize
        return [raw[i:i + size] for i in range(0, n * size, size)]


_DEFAULT_CODEC = MetricsCodec()


def encode_metrics(columns: Mapping[str, np.ndarray], delta: float) -> list[bytes]:
    """Metrics messages (no law columns), one per row; see ``MetricsCodec``."""
    return _DEFAULT_CODEC.encode(columns, delta)
