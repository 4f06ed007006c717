"""What compiled code and hot loops need from ``KheperaPhysics``: raw addresses, views, the
stepping function, and where MuJoCo's ``mj_step`` lives."""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import mujoco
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


@lru_cache(maxsize=1)
def mj_step_address() -> int | None:
    """Address of ``mj_step`` in the MuJoCo library the bindings already loaded, or None where
    it cannot be found (a compiled loop then cannot run)."""
    here = Path(mujoco.__file__).parent
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll"):
        for path in sorted(here.glob(pattern)):
            try:
                return ctypes.cast(ctypes.CDLL(str(path)).mj_step, ctypes.c_void_p).value
            except (OSError, AttributeError):
                continue
    return None


class StepHandles(NamedTuple):
    """``KheperaPhysics.step_handles()``: the stepping function, its arguments and the warning
    counters with their bytes at the start of the run."""

    mj_step: Callable[..., None]
    model: mujoco.MjModel
    data: mujoco.MjData
    warning_counts: np.ndarray
    warning_bytes: bytes
