"""The twin's units: simulation time is integer nanoseconds (``t_ns``); QTM speaks millimetres."""

from __future__ import annotations

NS_PER_S = 1_000_000_000
"""Nanoseconds per second."""

MM_PER_M = 1000.0
"""Millimetres per metre (QTM positions are in mm)."""
