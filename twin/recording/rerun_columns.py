"""Arrow columns for rerun's ``send_chunks``: scalars, vectors, line strips and the time index.

rerun costs about 0.1 ms per chunk whatever its length, so every temporal entity goes in as one
column per send; these helpers build the pyarrow arrays once, without per-row Python.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

TIMELINE = "sim_time"
EVENTS_SO_FAR = "events_so_far"
"""Entity of the text document listing the events up to each event's time (the viewer shows
the latest at the cursor, so it lists what happened up to the cursor, never after)."""

_FLOAT_ITEM = pa.field("item", pa.float32(), nullable=False)


class _Arrow:
    """A ready pyarrow array as a rerun ``ComponentBatchLike`` (skips per-call conversion)."""

    def __init__(self, array: pa.Array) -> None:
        self._array = array

    def as_arrow_array(self) -> pa.Array:
        return self._array


def time_column(t_ns: np.ndarray) -> rr.TimeColumn:
    """The ``sim_time`` index as integer nanoseconds (float seconds would misalign rows)."""
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t_ns, dtype=np.int64).astype("m8[ns]"))


def scalar_column(values: np.ndarray) -> rr.ComponentColumn:
    """An (n, k) float array as a Scalars column: n rows of k series each."""
    n, k = values.shape
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).reshape(-1))
    offsets = np.arange(0, n * k + 1, k, dtype=np.int32)
    return rr.ComponentColumn(rr.Scalars.descriptor_scalars(), _Arrow(flat), offsets=offsets)


def _vectors(values: np.ndarray) -> pa.FixedSizeListArray:
    """(n, k) numbers as rerun's Vec3D / Quaternion datatype: k non-null float32 per item."""
    k = values.shape[1]
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, type=pa.list_(_FLOAT_ITEM, k))


def vector_column(descriptor: Any, values: np.ndarray) -> rr.ComponentColumn:
    """One (k,)-vector per row (e.g. Transform3D translation, quaternion)."""
    n = len(values)
    return rr.ComponentColumn(descriptor, _Arrow(_vectors(values)),
                              offsets=np.arange(n + 1, dtype=np.int32))


def strip_column(points: np.ndarray) -> rr.ComponentColumn:
    """A single row holding one 3-D line strip through ``points`` (m, 3)."""
    inner = _vectors(points)
    strip = pa.ListArray.from_arrays(
        pa.array([0, len(points)], type=pa.int32()), inner,
        type=pa.list_(pa.field("item", inner.type, nullable=False)),
    )
    return rr.ComponentColumn(rr.LineStrips3D.descriptor_strips(), _Arrow(strip),
                              offsets=np.array([0, 1], dtype=np.int32))


def segment_column(start: np.ndarray, points: np.ndarray) -> rr.ComponentColumn:
    """One row per point of ``points`` (n, 3), each a two-point strip from the point before it
    (``start`` (3,) for the first row) to the point itself: a trail drawn tick by tick."""
    n = len(points)
    pairs = np.empty((2 * n, 3), dtype=np.float64)
    pairs[0::2] = np.vstack([start[None, :], points[:-1]])
    pairs[1::2] = points
    inner = _vectors(pairs)
    strips = pa.ListArray.from_arrays(
        pa.array(np.arange(0, 2 * n + 1, 2, dtype=np.int32)), inner,
        type=pa.list_(pa.field("item", inner.type, nullable=False)),
    )
    return rr.ComponentColumn(rr.LineStrips3D.descriptor_strips(), _Arrow(strips),
                              offsets=np.arange(n + 1, dtype=np.int32))


def heading_quaternions(heading_rad: np.ndarray) -> np.ndarray:
    """Rotations about +z by psi as (x, y, z, w) quaternions, shape (n, 4)."""
    half = 0.5 * np.asarray(heading_rad, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.column_stack([zeros, zeros, np.sin(half), np.cos(half)])


def circle_points(center_xy: Sequence[float], radius_m: float, count: int = 181) -> np.ndarray:
    """Closed polyline of a circle in the z = 0 plane, shape (count, 3) [m]."""
    angle = np.linspace(0.0, 2 * math.pi, count)
    return np.column_stack([
        center_xy[0] + radius_m * np.cos(angle),
        center_xy[1] + radius_m * np.sin(angle),
        np.zeros(count),
    ])
