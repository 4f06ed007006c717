"""Read a run folder back from its files: run.rrd, run.mcap, summary.json, trace.csv.

Nothing here trusts memory: every figure comes from the files, with the official readers
(``rerun.chunk.RrdReader`` and the ``mcap`` stream reader, ``mcap_protobuf`` decoders built from
the schemas embedded in the file). A recording whose writer was killed is read up to its last
complete record and reported as ``truncated``:

- .rrd without footer: ``RrdReader.stream()`` still reads every flushed chunk; a file cut inside
  a frame is first repaired into a temporary copy with ``rerun rrd merge --continue-on-error``.
- .mcap without summary/footer: read record by record until the stream breaks off.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from twin.errors import RecordingError

RRD_NAME = "run.rrd"
MCAP_NAME = "run.mcap"
SUMMARY_NAME = "summary.json"
TRACE_NAME = "trace.csv"
SCENARIO_NAME = "scenario.toml"
TIMELINE = "sim_time"


@dataclass(frozen=True)
class RecordedEvent:
    """An event as found in a recording: time [ns], kind, severity and message."""

    t_ns: int
    kind: str
    level: str
    message: str


@dataclass(frozen=True)
class EntityInfo:
    """One rerun entity: temporal rows on ``sim_time`` (static rows counted apart)."""

    path: str
    rows: int = 0
    static_rows: int = 0
    chunks: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass(frozen=True)
class RrdReport:
    """What a run.rrd holds. ``truncated``: no footer (the writer never closed it)."""

    path: Path
    size_bytes: int
    truncated: bool
    repaired: bool
    has_blueprint: bool
    entities: Mapping[str, EntityInfo]
    events: tuple[RecordedEvent, ...]
    info: Mapping[str, Any] | None
    summary: Mapping[str, Any] | None

    @property
    def span_ns(self) -> tuple[int, int] | None:
        firsts = [e.first_ns for e in self.entities.values() if e.first_ns is not None]
        lasts = [e.last_ns for e in self.entities.values() if e.last_ns is not None]
        return (min(firsts), max(lasts)) if firsts else None


@dataclass(frozen=True)
class ChannelInfo:
    """One MCAP channel: topic, schema name and encoding, message count and time span [ns]."""

    topic: str
    schema: str
    encoding: str
    messages: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass(frozen=True)
class McapReport:
    """What a run.mcap holds. ``truncated``: no footer, or the data broke off mid-record."""

    path: Path
    size_bytes: int
    truncated: bool
    chunks: int
    channels: Mapping[str, ChannelInfo]
    events: tuple[RecordedEvent, ...]
    metadata: Mapping[str, Mapping[str, str]]
    error: str | None = None

    @property
    def schemas(self) -> tuple[str, ...]:
        return tuple(sorted({c.schema for c in self.channels.values()}))

    @property
    def span_ns(self) -> tuple[int, int] | None:
        firsts = [c.first_ns for c in self.channels.values() if c.first_ns is not None]
        lasts = [c.last_ns for c in self.channels.values() if c.last_ns is not None]
        return (min(firsts), max(lasts)) if firsts else None

    def metadata_json(self, name: str) -> Mapping[str, Any] | None:
        record = self.metadata.get(name)
        return json.loads(record["json"]) if record and "json" in record else None


@dataclass(frozen=True)
class TraceReport:
    """trace.csv: rows and the simulated time they cover [s]."""

    path: Path
    rows: int
    first_s: float | None
    last_s: float | None


@dataclass(frozen=True)
class RunReport:
    """Everything a run folder holds; a file that is absent is ``None``, one that cannot be read
    is named in ``problems``."""

    run_dir: Path
    summary: Mapping[str, Any] | None
    scenario: Mapping[str, Any] | None
    trace: TraceReport | None
    rrd: RrdReport | None
    mcap: McapReport | None
    problems: tuple[str, ...] = field(default=())


# ----------------------------------------------------------------------------- rerun
def rerun_executable() -> str | None:
    """The ``rerun`` CLI of this environment (next to the interpreter), else on PATH."""
    local = Path(sys.executable).with_name("rerun")
    return str(local) if local.exists() else shutil.which("rerun")


@contextmanager
def _readable_rrd(path: Path) -> Iterator[tuple[Any, bool]]:
    """An ``RrdReader`` on ``path`` or, if a frame is cut off, on a repaired temporary copy.

    Yields (reader, repaired).
    """
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer" is reported by us, as truncated
        try:
            reader = RrdReader(path)
            reader.recordings()
            yield reader, False
            return
        except RuntimeError as error:
            problem = str(error)
        exe = rerun_executable()
        if exe is None:
            raise RecordingError(f"{path}: unreadable ({problem}); no rerun CLI to repair it")
        with tempfile.TemporaryDirectory() as tmp:
            fixed = Path(tmp) / "repaired.rrd"
            done = subprocess.run(
                [exe, "rrd", "merge", "--continue-on-error", str(path), "-o", str(fixed)],
                capture_output=True, text=True, check=False,
            )
            if done.returncode != 0 or not fixed.exists():
                raise RecordingError(f"{path}: unreadable ({problem}); repair failed: "
                                     f"{done.stderr.strip()[-300:]}")
            yield RrdReader(fixed), True


def _has_footer(reader: Any) -> bool:
    try:
        reader.store()
    except (RuntimeError, ValueError):
        return False
    return True


def _time_span(batch: Any) -> tuple[int | None, int | None]:
    if TIMELINE not in batch.schema.names or batch.num_rows == 0:
        return None, None
    times = batch.column(TIMELINE).cast("int64").to_numpy()
    return int(times.min()), int(times.max())


def _merge_entity(info: EntityInfo | None, path: str, chunk: Any) -> EntityInfo:
    info = info or EntityInfo(path)
    rows, static_rows, first, last = info.rows, info.static_rows, info.first_ns, info.last_ns
    if chunk.is_static:
        static_rows += chunk.num_rows
    else:
        rows += chunk.num_rows
        lo, hi = _time_span(chunk.to_record_batch())
        if lo is not None:
            first = lo if first is None else min(first, lo)
            last = hi if last is None else max(last, hi)
    return EntityInfo(path, rows, static_rows, info.chunks + 1, first, last)


def _text_of(batch: Any, component: str) -> list[str]:
    column = batch.column(component).to_pylist()
    return [item[0] if isinstance(item, list) else item for item in column]


_EVENT_TIME = re.compile(r"^\s*-?\d+\.\d+ s  ")
"""The time that leads an event's text in run.rrd (``rerun_scene.event_text``)."""


def _events_from(batch: Any) -> list[RecordedEvent]:
    if TIMELINE not in batch.schema.names or "TextLog:text" not in batch.schema.names:
        return []  # not written by RerunSink (e.g. converted from MCAP)
    times = batch.column(TIMELINE).cast("int64").to_pylist()
    texts = _text_of(batch, "TextLog:text")
    names = batch.schema.names
    levels = _text_of(batch, "TextLog:level") if "TextLog:level" in names else ["INFO"] * len(texts)
    out = []
    for t, text, level in zip(times, texts, levels, strict=True):
        kind, _, message = _EVENT_TIME.sub("", text, count=1).partition(": ")
        out.append(RecordedEvent(int(t), kind, level or "INFO", message))
    return out


def _json_document(batch: Any) -> Mapping[str, Any] | None:
    if "TextDocument:text" not in batch.schema.names:
        return None
    try:
        return json.loads(_text_of(batch, "TextDocument:text")[-1])
    except (ValueError, IndexError):
        return None


def read_rrd(path: str | Path) -> RrdReport:
    """Entities with their row counts and time spans, events, run info and summary of a .rrd."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    entities: dict[str, EntityInfo] = {}
    events: list[RecordedEvent] = []
    docs: dict[str, Mapping[str, Any]] = {}
    with _readable_rrd(path) as (reader, repaired):
        footer = (not repaired) and _has_footer(reader)
        has_blueprint = bool(reader.blueprints())
        for chunk in reader.stream().to_chunks():
            name = chunk.entity_path
            entities[name] = _merge_entity(entities.get(name), name, chunk)
            if name == "/events" and not chunk.is_static:
                events.extend(_events_from(chunk.to_record_batch()))
            elif name in ("/run/info", "/run/summary"):
                docs[name] = _json_document(chunk.to_record_batch())
    return RrdReport(
        path=path, size_bytes=path.stat().st_size, truncated=not footer, repaired=repaired,
        has_blueprint=has_blueprint, entities=entities,
        events=tuple(sorted(events, key=lambda e: e.t_ns)),
        info=docs.get("/run/info"), summary=docs.get("/run/summary"),
    )


def rrd_columns(path: str | Path, entity: str, component: str) -> tuple[np.ndarray, list[Any]]:
    """(t_ns, values) of one temporal component of one entity, in time order; each value is the
    row's list of instances (e.g. the k series of a ``plots/*`` entity)."""
    path = Path(path)
    times: list[int] = []
    values: list[Any] = []
    with _readable_rrd(path) as (reader, _):
        stream = reader.stream().filter(content=entity, has_timeline=TIMELINE)
        for chunk in stream.to_chunks():
            batch = chunk.to_record_batch()
            if component not in batch.schema.names:
                continue
            times.extend(batch.column(TIMELINE).cast("int64").to_pylist())
            values.extend(batch.column(component).to_pylist())
    order = np.argsort(np.asarray(times, dtype=np.int64), kind="stable")
    return np.asarray(times, dtype=np.int64)[order], [values[i] for i in order]


def rrd_series(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(t_ns, values (n, k)) of a multi-series ``Scalars`` entity such as ``/plots/range``."""
    t, rows = rrd_columns(path, entity, "Scalars:scalars")
    values = np.array([[math.nan if v is None else v for v in row] for row in rows], dtype=float)
    return t, values.reshape(len(t), -1)


# ----------------------------------------------------------------------------- MCAP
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
        RecordedEvent(t, log.name, _LOG_LEVEL_NAMES.get(log.level, "INFO"), log.message)
        for _topic, t, log in iter_mcap_messages(path, ("/events",))
    )
    return McapReport(
        path=path, size_bytes=path.stat().st_size, truncated=not footer or error is not None,
        chunks=chunks, channels={c.topic: c for c in channels.values()},
        events=tuple(sorted(events, key=lambda e: e.t_ns)), metadata=metadata, error=error,
    )


_LOG_LEVEL_NAMES = {1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "FATAL"}


def mcap_metrics(path: str | Path) -> dict[str, np.ndarray]:
    """The ``/metrics`` channel as columns (one entry per Metrics field, in time order)."""
    from twin.recording.mcap_sink import METRICS_FIELDS

    messages = [m for _t, _time, m in iter_mcap_messages(path, ("/metrics",))]
    out = {}
    for name, dtype in METRICS_FIELDS:
        out[name] = np.array([getattr(m, name) for m in messages], dtype=dtype)
    order = np.argsort(out["t_ns"], kind="stable")
    return {k: v[order] for k, v in out.items()}


# ----------------------------------------------------------------------------- the run folder
def _read_json(path: Path) -> Mapping[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise RecordingError(f"{path}: {error}") from None


def _read_toml(path: Path) -> Mapping[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise RecordingError(f"{path}: {error}") from None


def read_trace(path: Path) -> TraceReport:
    from twin.recording.csv_sink import read_trace_csv

    t = read_trace_csv(path)["t_s"]
    return TraceReport(path, int(t.size), float(t[0]) if t.size else None,
                       float(t[-1]) if t.size else None)


def read_run(run_dir: str | Path) -> RunReport:
    """Read every file of a run folder that exists; unreadable ones are listed in ``problems``."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RecordingError(f"{run_dir}: not a run folder (no such directory)")
    problems: list[str] = []

    def attempt(name: str, reader: Callable[[Path], Any]) -> Any:
        path = run_dir / name
        if not path.exists():
            return None
        try:
            return reader(path)
        except RecordingError as error:
            problems.append(str(error))
        except Exception as error:  # a broken file must not hide the others
            problems.append(f"{path}: {type(error).__name__}: {error}")
        return None

    report = RunReport(
        run_dir=run_dir,
        summary=attempt(SUMMARY_NAME, _read_json),
        scenario=attempt(SCENARIO_NAME, _read_toml),
        trace=attempt(TRACE_NAME, read_trace),
        rrd=attempt(RRD_NAME, read_rrd),
        mcap=attempt(MCAP_NAME, read_mcap),
        problems=tuple(problems),
    )
    return _unfinished(report)


def _unfinished(report: RunReport) -> RunReport:
    """A run whose recordings are complete but which has no summary.json did not finish: the
    recorder process closed them after the run process died. Say so (with their last error
    event) as a problem, since every file on its own reads as complete."""
    recordings = [r for r in (report.mcap, report.rrd) if r is not None and not r.truncated]
    if report.summary is not None or not recordings or (report.run_dir / SUMMARY_NAME).exists():
        return report
    last = next((r.events[-1] for r in recordings if r.events), None)
    ending = f"; the recordings end with: {last.message}" if last and last.kind == "error" else ""
    problem = f"{report.run_dir / SUMMARY_NAME}: missing, the run did not finish{ending}"
    return dataclasses.replace(report, problems=(*report.problems, problem))
