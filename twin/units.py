"""The twin's one clock unit: simulation time is integer nanoseconds (``t_ns``)."""

from __future__ import annotations

NS_PER_S = 1_000_000_000
"""Nanoseconds per second."""
