"""Checks on the inputs of the laws, the certificate and the reference model."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twin.errors import NonFiniteInputError, ParameterError

DIRECTIONS = ("cw", "ccw")


def _is_scalar(x: Any) -> bool:
    return isinstance(x, (float, int))


def _require_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise NonFiniteInputError(name, value)


def _finite_array(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    finite = np.isfinite(arr)
    if not finite.all():
        raise NonFiniteInputError(name, arr[~finite].flat[0].item())
    return arr


def _require_positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, "must be a number")
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(name, value, "must be finite and > 0")


def _require_direction(direction: Any) -> str:
    if direction not in DIRECTIONS:
        raise ParameterError("direction", direction, f"must be one of {', '.join(DIRECTIONS)}")
    return direction
