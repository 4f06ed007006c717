"""What compiled code and hot loops need from ``KheperaPhysics``: the stepping function, the
bindings' objects it takes, and views onto mjData."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np


class RawHandles(NamedTuple):
    """``KheperaPhysics.raw_handles()``: what compiled code needs to step and read this model.

    ``mj_step`` is MuJoCo's public ``mujoco.mj_step(model, data, nstep)``, ``model`` and ``data``
    the bindings' objects it takes. The arrays are numpy views onto mjData (valid as long as
    the ``KheperaPhysics`` lives; a view keeps its buffer alive): ``qfree`` the free joint's qpos
    (x, y, z, qw, qx, qy, qz), ``warning_counts`` the int32 warning counters (strided),
    ``warnings_seen`` a copy of them when the handles were taken.
    """

    mj_step: Callable[..., None]
    model: mujoco.MjModel
    data: mujoco.MjData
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


class StepHandles(NamedTuple):
    """``KheperaPhysics.step_handles()``: the stepping function, its arguments and the warning
    counters with their bytes at the start of the run."""

    mj_step: Callable[..., None]
    model: mujoco.MjModel
    data: mujoco.MjData
    warning_counts: np.ndarray
    warning_bytes: bytes
