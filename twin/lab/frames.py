"""Frames of one rigid body (and optionally the target's body) from the stock ``qtm-rt`` client,
for the lab runner."""

from __future__ import annotations

import asyncio
import math
import xml.etree.ElementTree as ET
from typing import Any

from twin.clock import WALL, Clock
from twin.errors import LabError
from twin.robot.mocap import MocapFrame
from twin.units import MM_PER_M, NS_PER_S

__all__ = ["FrameReceiver", "LabError", "body_index", "body_xy"]


def body6d_to_pose(position_mm: tuple[float, ...], rotation: tuple[float, ...]
                   ) -> tuple[float, float, float, float]:
    """Inverse of :func:`pose_to_body6d`: (x_m, y_m, z_m, yaw_rad); NaN stays NaN.

    position_mm: (x, y, z) [mm]; rotation: 9 column-major entries, yaw = atan2(m[1], m[0]) [rad].
    """
    x, y, z = (float(v) / MM_PER_M for v in position_mm)
    return x, y, z, math.atan2(float(rotation[1]), float(rotation[0]))



def body_index(xml_text: str | bytes, name: str) -> int:
    """Index of rigid body ``name`` in a ``GetParameters 6D`` answer; LabError if absent."""
    root = ET.fromstring(xml_text)
    names = [(n.text or "").strip() for n in root.findall("*/Body/Name")]
    if name not in names:
        raise LabError(f"rigid body {name!r} not in QTM's 6D settings (bodies: {names})")
    return names.index(name)


def body_xy(bodies: Any, index: int | None) -> tuple[float, float]:
    """(x, y) [m] of body ``index`` of a packet's 6D bodies; NaN when not tracked (no index, no
    such body in the packet, or QTM lost it this frame)."""
    if index is None or index >= len(bodies):
        return math.nan, math.nan
    position, rotation = bodies[index]
    x, y, _z, yaw = body6d_to_pose(tuple(position), tuple(rotation.matrix))
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
        return math.nan, math.nan
    return x, y


class FrameReceiver:
    """The ``on_packet`` callback: keeps the newest frame of one body, with its arrival time.

    ``arrival_ns`` of the frames it returns is on the runner's clock (monotonic ns since ``t0``);
    ``capture_ns`` is QTM's timestamp [ns] on QTM's own clock. Arrivals are read on ``clock``.
    ``target_index``: the index of the target's body in the 6D data (``lab.target_body``);
    each frame then carries the target's position of the same packet in ``target_x_m``,
    ``target_y_m`` [m] (NaN when QTM lost the target that frame); None: NaN always (the
    controller uses the scenario's fixed H).
    """

    def __init__(self, body_index: int, clock: Clock = WALL,
                 target_index: int | None = None) -> None:
        self.body_index = body_index
        self.target_index = target_index
        self.clock = clock
        self.t0_ns: int | None = None
        self.newest: MocapFrame | None = None  # arrival_ns absolute (monotonic)
        self.last_valid: MocapFrame | None = None
        self.received = 0
        self.lost = 0
        self.max_gap_s = 0.0
        self.first_valid = asyncio.Event()

    def on_packet(self, packet: Any) -> None:
        now = self.clock.now_ns()
        got = packet.get_6d()
        if got is None or self.body_index >= len(got[1]):
            return
        position, rotation = got[1][self.body_index]
        x, y, _, yaw = body6d_to_pose(tuple(position), tuple(rotation.matrix))
        valid = math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)
        tx, ty = body_xy(got[1], self.target_index)
        frame = MocapFrame(int(packet.framenumber), int(packet.timestamp) * 1000, now,
                           x, y, yaw, valid, tx, ty)
        if self.newest is not None and self.t0_ns is not None:
            self.max_gap_s = max(self.max_gap_s, (now - self.newest.arrival_ns) / NS_PER_S)
        self.newest = frame
        self.received += self.t0_ns is not None
        if valid:
            self.last_valid = frame
            self.first_valid.set()
        elif self.t0_ns is not None:
            self.lost += 1

    def for_controller(self) -> MocapFrame | None:
        """The newest frame that arrived since t0, with arrival on the runner's clock."""
        frame = self.newest
        if frame is None or self.t0_ns is None or frame.arrival_ns < self.t0_ns:
            return None
        return frame._replace(arrival_ns=frame.arrival_ns - self.t0_ns)
