"""Closing a run's sinks: every one, whatever one of them raises."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from twin.trace.columns import TraceSink


def close_all(sinks: Sequence[TraceSink], summary: Mapping[str, Any] | None) -> list[str]:
    """Close every sink even if one of them raises; return what went wrong."""
    errors = []
    for sink in sinks:
        try:
            sink.close(summary)
        except Exception as exc:
            errors.append(f"{type(sink).__name__}: {type(exc).__name__}: {exc}")
    return errors
