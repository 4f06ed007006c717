"""The stand-in for Qualisys Track Manager: a QTM real-time protocol server (``twin serve``).

``protocol`` (packet framing), ``components`` (data components), ``commands`` / ``queries`` /
``control`` (the RT commands), ``params`` (``GetParameters`` XML), ``state`` (the measurement),
``markers`` (simulated 3D markers), ``pose_noise`` (six-axis 6D noise), ``settings``
(``SetParameters``), ``export`` (``Save``, the C3D file), ``discovery`` (UDP 22226), ``identity``
(the QTM version reported), ``connection`` (one client), ``server`` (the asyncio server). It knows
nothing of the simulator: ``twin serve`` feeds it poses. Names load on first use (PEP 562).
"""

from __future__ import annotations

from twin.lazy import lazy_attributes

_LAZY = {
    "QtmServer": "server",
    "DEFAULT_QTM_PORT": "config",
    "QtmServerConfig": "config",
    "MarkerNoise": "markers",
    "Body6D": "protocol",
    "QtmFrame": "protocol",
    "occluded_body": "protocol",
    "pose_to_body6d": "protocol",
    "encode_data": "components",
}
"""Public name -> its module, imported on first use (PEP 562)."""

__all__ = [*_LAZY]


__getattr__ = lazy_attributes(__name__, _LAZY)
