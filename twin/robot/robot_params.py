"""The robot's true parameters as a value type (scenario ``[robot_model]``), with their ranges.

No MuJoCo here (the scenario and the controller import it); ``robot_model`` writes them into
an MjModel. Defaults are the values of ``models/khepera4/khepera4.xml``; the README there says
where each comes from.
"""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class RobotModel:
    """True robot parameters [SI]. Defaults: the MJCF's values (models/khepera4/README.md).

    wheel_radius_m: tyre radius R [m]; axle_track_m: distance between the wheels' contact
      points [m]; motor_time_constant_s: wheel servo time constant J / kv [s];
      wheel_armature_kgm2: rotor and gearbox inertia at the wheel [kg m^2];
      wheel_accel_limit_radps2: wheel acceleration the torque limit allows [rad/s^2];
      tyre_friction: sliding friction coefficient of the tyres; mass_kg: total mass [kg].
    """

    wheel_radius_m: float = 0.021
    axle_track_m: float = 0.1054
    motor_time_constant_s: float = 0.00221275
    wheel_armature_kgm2: float = 1e-4
    wheel_accel_limit_radps2: float = 130.44854
    tyre_friction: float = 1.0
    mass_kg: float = 0.54


RANGES: dict[str, tuple[float, float]] = {
    "wheel_radius_m": (0.015, 0.03),
    "axle_track_m": (0.08, 0.13),
    "motor_time_constant_s": (0.001, 0.5),
    "wheel_armature_kgm2": (1e-6, 1e-2),
    "wheel_accel_limit_radps2": (10.0, 2000.0),
    "tyre_friction": (0.1, 3.0),
    "mass_kg": (0.3, 1.5),
}
"""Closed ranges the scenario validator enforces: the model stays physical and stable."""

KEYS = tuple(f.name for f in fields(RobotModel))
