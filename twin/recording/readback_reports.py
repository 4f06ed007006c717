"""What the read-back finds in a run folder: reports per file, as frozen dataclasses."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
    robots: Mapping[str, TraceReport | None] = field(default_factory=dict)
    """A fleet's folder: each robot's ``robots/<name>/trace.csv`` (None: absent); {} for one
    robot."""
    fleet: TraceReport | None = None
    """A fleet's folder: fleet.csv (rows, time span)."""
