"""The real lab: the lab runner, its robot client, QTM frames, interlocks and the lab log.

This is the code that runs against Qualisys Track Manager and the Khepera IV. It never loads the
simulator (``twin.sim``, MuJoCo) nor the stand-in that replaces the lab in a dry-run
(``twin.qtm``, ``twin.standin``): an import-linter contract says so.

``runner`` (``LabRunner``: the controller on the wall clock against QTM and the robot),
``runner_config``, ``session`` (``execute_lab``: a lab run into a folder; ``execute_fleet_lab``
for several robots), ``fleet`` (``FleetLabRunner``: one QTM connection, one runner per robot),
``frames`` (QTM 6D
frames -> poses), ``robot_client`` and ``robot_protocol`` (the robot's line protocol),
``interlocks`` (geofence, command clamp, loop timing), ``lab_log`` and ``lab_summary`` (what a
lab run writes). Names load on first use (PEP 562).
"""

from __future__ import annotations

from twin.lazy import lazy_attributes

_LAZY = {
    "LabRunner": "runner",
    "RunnerConfig": "runner_config",
    "execute_lab": "session",
    "execute_fleet_lab": "session",
    "FleetLabRunner": "fleet",
    "member_configs": "fleet",
    "FrameReceiver": "frames",
    "body6d_to_pose": "frames",
    "body_index": "frames",
    "body_xy": "frames",
    "RobotClient": "robot_client",
    "RobotStream": "robot_client",
    "send_stop_blocking": "robot_client",
    "DEFAULT_ROBOT_PORT": "robot_protocol",
    "MAX_TIMEOUT_MS": "robot_protocol",
    "Geofence": "interlocks",
    "LoopTiming": "interlocks",
    "clamp_command": "interlocks",
    "FRAMES_CSV": "lab_log",
    "TARGETS_CSV": "lab_log",
    "TICKS_CSV": "lab_log",
    "WHEELS_CSV": "lab_log",
    "LabLog": "lab_log",
}
"""Public name -> its module, imported on first use (PEP 562)."""

__all__ = [*_LAZY]


__getattr__ = lazy_attributes(__name__, _LAZY)
