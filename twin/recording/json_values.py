"""``json.dumps(..., default=json_default)`` for the recorders' JSON documents."""

from __future__ import annotations

from typing import Any

__all__ = ["json_default"]


def json_default(value: Any) -> Any:
    """A numpy scalar as its Python value, a set or tuple as a list, anything else as its str."""
    if hasattr(value, "item"):
        return value.item()
    if isinstance(value, (set, tuple)):
        return list(value)
    return str(value)
