"""Read run.rrd back with rerun's own chunk reader (``rerun.chunk.RrdReader``).

A file without footer (writer killed) is still read chunk by chunk; one cut inside a frame is
first repaired into a temporary copy with ``rerun rrd merge --continue-on-error``.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import RecordingError
from twin.recording.readback_reports import TIMELINE, EntityInfo, RecordedEvent, RrdReport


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
        except RuntimeError as error:
            problem = str(error)
        else:
            # outside the try: an error in the caller's block must not be taken for a file
            # that needs repair (that would yield a second time)
            yield reader, False
            return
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
