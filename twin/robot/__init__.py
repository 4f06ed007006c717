"""The Khepera IV: its numbers, wheel commands and link, the simulated sensors, and its physics.

``hardware`` (the nominal numbers the controller converts with), ``drive`` (unicycle -> wheel
speed units, the command link), ``mocap`` (simulated QTM frames), ``ranging`` (a ranging radio
and the feed of its readings), ``robot_params`` and ``robot_model`` (the robot's true parameters
and how they map onto the MuJoCo model), ``handles`` (what compiled code takes from the
physics), ``physics`` (``KheperaPhysics``, ``FleetPhysics`` for N robots in one scene and its
per-robot ``RobotBody``: the one module that imports MuJoCo).

The physics names load MuJoCo, so they are imported on first use (PEP 562): importing
``twin.robot`` or any of its other modules does not load MuJoCo.
"""

from __future__ import annotations

from twin.lazy import lazy_attributes
from twin.robot.drive import (
    STOP,
    CommandLink,
    WheelCommand,
    due_ns,
    from_speed_units,
    to_speed_units,
    unicycle_to_wheels,
    wheel_command,
)
from twin.robot.hardware import (
    BODY_RADIUS_M,
    MAX_SPEED_UNITS,
    MAX_WHEEL_SPEED_MPS,
    SPEED_UNIT_MPS,
    WHEEL_BASE_M,
    WHEEL_RADIUS_M,
)
from twin.robot.mocap import MocapConfig, MocapFrame, MocapSensor
from twin.robot.ranging import RadioRanging, RangeFeed, RangeReading, RangingConfig
from twin.robot.robot_params import RobotModel

_LAZY = {
    "FleetPhysics": "physics",
    "KheperaPhysics": "physics",
    "RobotBody": "physics",
    "SceneIndex": "physics",
    "apply_robot_model": "physics",
    "read_robot_model": "physics",
    "RawHandles": "physics",
}

__all__ = [
    *_LAZY, "BODY_RADIUS_M", "MAX_SPEED_UNITS", "MAX_WHEEL_SPEED_MPS", "SPEED_UNIT_MPS", "STOP",
    "WHEEL_BASE_M", "WHEEL_RADIUS_M", "CommandLink", "MocapConfig", "MocapFrame", "MocapSensor",
    "RadioRanging", "RangeFeed", "RangeReading", "RangingConfig", "RawHandles", "RobotModel",
    "WheelCommand", "due_ns", "from_speed_units", "to_speed_units", "unicycle_to_wheels",
    "wheel_command",
]


__getattr__ = lazy_attributes(__name__, _LAZY)
