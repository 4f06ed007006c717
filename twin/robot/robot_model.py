"""The robot's true physical parameters (scenario section ``[robot_model]``), applied to MjModel.

These are the properties of the robot the twin simulates; the controller keeps converting with
the nominal numbers of ``hardware.py``, as the lab script does on the real robot. Defaults are
the values of ``models/khepera4/khepera4.xml`` (README there says where each comes from), and a
value within ``SAME_RTOL`` of the compiled model's is not written, so a default scenario runs on
the very model MuJoCo compiled.

Derived quantities, with the effective wheel inertia J = m R^2 / 2 + I_wheel + armature [kg m^2]
(half the robot's mass m on each wheel, the wheel's own inertia about its axle, the armature):

- velocity gain kv = J / motor_time_constant_s [N m s/rad] (the small-signal time constant of
  the wheel servo, ``<velocity kv>``);
- torque limit = wheel_accel_limit_radps2 x J [N m] (``forcerange``);
- chassis mass = mass_kg - the two wheels' mass; the chassis inertia scales with it.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from twin.robot.robot_params import KEYS, RobotModel

__all__ = ["KEYS", "RobotModel", "apply_robot_model", "read_robot_model"]

SAME_RTOL = 1e-6
"""A value this close (relative) to the compiled model's counts as unchanged."""



_CHASSIS = "khepera4"
_WHEELS = ("left_wheel", "right_wheel")
_TYRES = ("left_tyre", "right_tyre")
_WHEEL_VISUALS = ("left_wheel_visual", "right_wheel_visual")


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise ValueError(f"scene has no {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}")
    return index


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=SAME_RTOL, abs_tol=0.0)


def read_robot_model(model: mujoco.MjModel) -> RobotModel:
    """The parameters a compiled MjModel carries (the inverse of ``apply_robot_model``)."""
    body = lambda name: _id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
    left, right = body(_WHEELS[0]), body(_WHEELS[1])
    tyre = _id(model, mujoco.mjtObj.mjOBJ_GEOM, _TYRES[0])
    actuator = _id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, _WHEELS[0])
    dof = model.jnt_dofadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, _WHEELS[0])]
    radius = float(model.geom_size[tyre][0])
    mass = float(model.body_subtreemass[body(_CHASSIS)])
    inertia = _wheel_inertia(model, radius, mass, float(model.dof_armature[dof]), left)
    return RobotModel(
        wheel_radius_m=radius,
        axle_track_m=float(np.linalg.norm(model.body_pos[left] - model.body_pos[right])),
        motor_time_constant_s=inertia / float(model.actuator_gainprm[actuator][0]),
        wheel_armature_kgm2=float(model.dof_armature[dof]),
        wheel_accel_limit_radps2=float(model.actuator_forcerange[actuator][1]) / inertia,
        tyre_friction=float(model.geom_friction[tyre][0]),
        mass_kg=mass,
    )


def _wheel_inertia(model: mujoco.MjModel, radius: float, mass: float, armature: float,
                   wheel_body: int) -> float:
    """J = m R^2 / 2 + I_wheel (about the axle, body y) + armature [kg m^2]."""
    return mass * radius * radius / 2.0 + float(model.body_inertia[wheel_body][1]) + armature


def apply_robot_model(model: mujoco.MjModel, params: RobotModel) -> dict[str, Any]:
    """Write every parameter that differs from the compiled model's into ``model``; returns the
    changed keys with their (old, new) values. Recomputes MuJoCo's derived constants
    (``mj_setConst``) when anything changed."""
    before = read_robot_model(model)
    changed = {k: (getattr(before, k), getattr(params, k)) for k in KEYS
               if not _same(getattr(before, k), getattr(params, k))}
    if not changed:
        return changed
    body = lambda name: _id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
    chassis = body(_CHASSIS)
    wheels = [body(name) for name in _WHEELS]
    tyres = [_id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in _TYRES]
    visuals = [_id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in _WHEEL_VISUALS]
    actuators = [_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) for name in _WHEELS]
    dofs = [model.jnt_dofadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in _WHEELS]
    radius = params.wheel_radius_m
    if "wheel_radius_m" in changed:
        for tyre, visual in zip(tyres, visuals, strict=True):
            model.geom_size[tyre][0] = radius
            model.geom_rbound[tyre] = radius
            model.geom_aabb[tyre][3:] = radius
            model.geom_size[visual][0] = radius
    if changed.keys() & {"wheel_radius_m", "axle_track_m"}:
        for sign, wheel in zip((1.0, -1.0), wheels, strict=True):
            model.body_pos[wheel][1] = sign * params.axle_track_m / 2.0
            model.body_pos[wheel][2] = radius
    if "mass_kg" in changed:
        wheel_mass = float(sum(model.body_mass[w] for w in wheels))
        scale = (params.mass_kg - wheel_mass) / float(model.body_mass[chassis])
        model.body_mass[chassis] *= scale
        model.body_inertia[chassis] *= scale
    for dof in dofs:
        model.dof_armature[dof] = params.wheel_armature_kgm2
    inertia = _wheel_inertia(model, radius, params.mass_kg, params.wheel_armature_kgm2, wheels[0])
    inertia_changed = bool(changed.keys() & {"wheel_radius_m", "mass_kg", "wheel_armature_kgm2"})
    for actuator in actuators:
        if inertia_changed or "motor_time_constant_s" in changed:
            kv = inertia / params.motor_time_constant_s
            model.actuator_gainprm[actuator][0] = kv
            model.actuator_biasprm[actuator][2] = -kv
        if inertia_changed or "wheel_accel_limit_radps2" in changed:
            torque = params.wheel_accel_limit_radps2 * inertia
            model.actuator_forcerange[actuator] = (-torque, torque)
    for tyre in tyres:
        model.geom_friction[tyre][0] = params.tyre_friction
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return changed
