"""The robot's true physical parameters (scenario section ``[robot_model]``): the maths of how
they map onto the MuJoCo model, with no MuJoCo here (``physics.apply_robot_model`` writes them).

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

from twin.robot.robot_params import KEYS, RobotModel

__all__ = [
    "KEYS", "SAME_RTOL", "RobotModel", "changed_keys", "torque_limit_nm", "velocity_gain",
    "wheel_inertia_kgm2",
]

SAME_RTOL = 1e-6
"""A value this close (relative) to the compiled model's counts as unchanged."""


def wheel_inertia_kgm2(mass_kg: float, radius_m: float, axle_inertia_kgm2: float,
                       armature_kgm2: float) -> float:
    """J = m R^2 / 2 + I_wheel + armature [kg m^2]: half the robot's mass m [kg] on each wheel of
    radius R [m], the wheel's own inertia about its axle, the rotor's armature."""
    return mass_kg * radius_m * radius_m / 2.0 + axle_inertia_kgm2 + armature_kgm2


def velocity_gain(inertia_kgm2: float, motor_time_constant_s: float) -> float:
    """kv = J / tau [N m s/rad]: the velocity servo whose small-signal time constant is tau [s]."""
    return inertia_kgm2 / motor_time_constant_s


def torque_limit_nm(accel_limit_radps2: float, inertia_kgm2: float) -> float:
    """The motor torque [N m] that gives the wheel acceleration limit [rad/s^2] on inertia J."""
    return accel_limit_radps2 * inertia_kgm2


def changed_keys(before: RobotModel, after: RobotModel) -> dict[str, tuple[float, float]]:
    """The keys whose values differ by more than ``SAME_RTOL``, with (before, after)."""
    return {
        k: (getattr(before, k), getattr(after, k))
        for k in KEYS
        if not math.isclose(getattr(before, k), getattr(after, k), rel_tol=SAME_RTOL, abs_tol=0.0)
    }
