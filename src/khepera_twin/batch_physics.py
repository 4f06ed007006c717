"""The batched path's view of ``KheperaPhysics``: where the robot sits in MuJoCo's vectors, and
the state a world starts from.

``physics.py`` is the one module that looks MuJoCo names up; the batch steps raw state rows, so it
takes the indices ``KheperaPhysics`` found (its private attributes, read here only) and the
initial state ``KheperaPhysics.reset`` builds.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from khepera_twin.batch_plan import WorldPlan
from khepera_twin.physics import KheperaPhysics

STATE = mujoco.mjtState.mjSTATE_INTEGRATION
"""The state a batch row holds: everything ``mj_step`` reads (incl. warm start and controls)."""
RECORD = (mujoco.mjtState.mjSTATE_QPOS | mujoco.mjtState.mjSTATE_QVEL,)
"""What ``rollout`` records after each substep: qpos then qvel."""


@dataclass(frozen=True)
class Layout:
    """Where ``KheperaPhysics`` keeps the robot in MuJoCo's vectors (its own index look-ups).

    qfree: qpos slice of the free joint (x, y, z, qw, qx, qy, qz); wheel_dofs: qvel indices
    (left, right); actuators: ctrl indices (left, right); wheel_radius_m [m].
    """

    qfree: slice
    wheel_dofs: tuple[int, int]
    actuators: tuple[int, int]
    wheel_radius_m: float
    nu: int

    @classmethod
    def of(cls, physics: KheperaPhysics) -> Layout:
        qpos, raw = physics.data.qpos, physics.raw_handles()
        start = (raw.qfree.ctypes.data - qpos.ctypes.data) // qpos.itemsize
        dofs = (raw.left_dof, raw.right_dof)
        actuators = (raw.left_actuator, raw.right_actuator)
        return cls(
            slice(start, start + 7), dofs, actuators, physics.wheel_radius_m, physics.model.nu
        )


def initial_state(physics: KheperaPhysics, plan: WorldPlan) -> np.ndarray:
    """The MuJoCo integration state a world starts from, as ``loop.Plant`` leaves it."""
    r = plan.scenario.robot
    physics.reset(r.x_m, r.y_m, r.heading_rad, 0.0 if r.start_from_rest else r.speed_mps)
    if not r.start_from_rest:
        physics.set_wheel_speeds(r.speed_mps, r.speed_mps)
    state = np.empty(mujoco.mj_stateSize(physics.model, STATE))
    mujoco.mj_getState(physics.model, physics.data, state, STATE)
    return state
