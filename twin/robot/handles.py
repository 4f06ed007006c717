"""What compiled code needs from ``KheperaPhysics``: raw addresses and views (no MuJoCo here)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class RawHandles(NamedTuple):
    """``KheperaPhysics.raw_handles()``: what C code needs to step and read this model.

    The arrays are numpy views onto mjData (valid as long as the ``KheperaPhysics`` lives):
    ``qfree`` the free joint's qpos (x, y, z, qw, qx, qy, qz), ``warning_counts`` the int32
    warning counters (strided), ``warnings_seen`` a copy of them when the handles were taken.
    """

    model_address: int
    data_address: int
    qfree: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    left_dof: int
    right_dof: int
    left_actuator: int
    right_actuator: int
    wheel_radius_m: float
    warning_counts: np.ndarray
    warnings_seen: np.ndarray
