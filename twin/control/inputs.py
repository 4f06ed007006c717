"""Checks on the inputs of the laws, the certificate and the reference model."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twin.errors import NonFiniteInputError, ParameterError

DIRECTIONS = ("cw", "ccw")


def is_scalar(x: Any) -> bool:
    """Whether ``x`` is a plain Python number (the laws' ``math`` path) rather than an array."""
    return isinstance(x, (float, int))


def require_finite(name: str, value: float) -> None:
    """Raise ``NonFiniteInputError(name, value)`` unless ``value`` is finite."""
    if not math.isfinite(value):
        raise NonFiniteInputError(name, value)


def finite_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float array; ``NonFiniteInputError`` naming its first non-finite entry."""
    arr = np.asarray(value, dtype=float)
    finite = np.isfinite(arr)
    if not finite.all():
        raise NonFiniteInputError(name, arr[~finite].flat[0].item())
    return arr


def require_positive(name: str, value: Any) -> None:
    """Raise ``ParameterError`` unless ``value`` is a real number (not a bool), finite and > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, value, "must be a number")
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(name, value, "must be finite and > 0")


def require_direction(direction: Any) -> str:
    """``direction`` if it is "cw" or "ccw", else ``ParameterError``."""
    if direction not in DIRECTIONS:
        raise ParameterError("direction", direction, f"must be one of {', '.join(DIRECTIONS)}")
    return direction
