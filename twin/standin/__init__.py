"""What replaces the lab in a dry-run: ``twin serve`` (the twin's plant paced to a clock - the
wall clock, or a ``twin.clock.VirtualClock`` in tests - behind the QTM stand-in and a robot
endpoint), the robot servers (Python, and the robot's own C server on
its shim) and ``twin dryrun`` (serve + the real lab runner on loopback, against the offline run).

``serve`` (``TwinServer``; the function ``serve.serve`` is imported from its module),
``robot_server`` and ``robot_server_c``, ``dryrun`` (``fleet_dryrun`` for several robots),
``truth`` (the true poses a dry-run compares with), ``loop_thread``. Names load on first use
(PEP 562): serve runs the simulator.
"""

from __future__ import annotations

from twin.lazy import lazy_attributes

_LAZY = {
    "ServeConfig": "serve",
    "TwinServer": "serve",
    "ROBOT_SERVERS": "robot_server",
    "RobotServer": "robot_server",
    "make_robot_server": "robot_server",
    "CRobotServer": "robot_server_c",
    "DryRunOptions": "dryrun",
    "format_report": "dryrun",
    "run_dryrun": "dryrun",
    "format_fleet_report": "fleet_dryrun",
    "run_fleet_dryrun": "fleet_dryrun",
    "write_truth": "truth",
}
"""Public name -> its module, imported on first use (PEP 562)."""

__all__ = [*_LAZY]


__getattr__ = lazy_attributes(__name__, _LAZY)
