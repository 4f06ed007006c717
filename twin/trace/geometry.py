"""Element-wise geometry of logged poses, float for float what the per-tick code computes.

The loop and the estimator call ``math.hypot`` and ``math.atan2`` per tick; numpy's vectorised
functions differ from them in the last bit on some inputs, so the block-wise derivation maps the
``math`` functions over the column instead.
"""

from __future__ import annotations

import math

import numpy as np

from twin.control.bearing import wrap_bearing


def hypot(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Element-wise ``math.hypot`` [m]."""
    return np.array(list(map(math.hypot, dx.tolist(), dy.tolist())), dtype=float)


def atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Element-wise ``math.atan2`` [rad]."""
    return np.array(list(map(math.atan2, y.tolist(), x.tolist())), dtype=float)


def frame_bearing(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, tx: float,
                  ty: float) -> np.ndarray:
    """theta = (psi - atan2(H_y - y, H_x - x)) mod 2 pi [rad], the paper's bearing
    (``control.bearing``) of every logged pose."""
    return wrap_bearing(yaw - atan2(ty - y, tx - x))
