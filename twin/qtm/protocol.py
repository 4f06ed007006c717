"""Pure encode/decode of Qualisys QTM real-time (RT) protocol packets, little-endian (1.8 ... 1.25).

Every packet is an 8-byte header ``<uint32 size, uint32 type>`` (size counts the header) followed
by ``size - 8`` bytes of payload. Text payloads (command, error, XML) are NUL-terminated ASCII.
A data packet holds a frame header ``<int64 timestamp [us], uint32 frame number, uint32 component
count>`` and components ``<uint32 size (incl. its 8-byte header), uint32 type>``; the frame
(``QtmFrame``, ``Body6D``) is here, its components (6D, 3D, residuals, Euler) are encoded in
``components`` (``encode_data``, the one encoder of a data packet: the one the server sends). An
occluded body is all NaN. See the QTM RT protocol documentation and the stock client
``qtm_rt/packet.py``, whose decoder the tests read our packets with.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from twin.errors import ProtocolError
from twin.units import MM_PER_M

PROTOCOL_VERSION = "1.25"
"""Newest RT protocol version the twin speaks (the stock ``qtm-rt`` 3.x client asks for it)."""

WELCOME = "QTM RT Interface connected"
"""First command packet after accept; the stock client compares these exact bytes."""

HEADER = struct.Struct("<II")
FRAME_HEADER = struct.Struct("<qII")
COMPONENT_HEADER = struct.Struct("<II")
SIXD_HEADER = struct.Struct("<ihh")
"""A 6D component's header: body count, 2-D drop rate, out-of-sync rate."""

MAX_INCOMING_PACKET_BYTES = 16 * 1024
"""Largest packet a client may send [bytes]; commands are tens of bytes, so more is an attack
or garbage. A bigger header size is refused and the connection closed."""


class PacketType(IntEnum):
    """Packet type field of the RT header."""

    ERROR = 0
    COMMAND = 1
    XML = 2
    DATA = 3
    NO_MORE_DATA = 4
    C3D_FILE = 5
    EVENT = 6
    DISCOVER = 7
    QTM_FILE = 8


NAN9 = (math.nan,) * 9


@dataclass(frozen=True)
class Body6D:
    """One rigid body of a 6D component.

    position_mm: (x, y, z) in the QTM global frame [mm] (NaN when occluded).
    rotation: 3x3 rotation matrix body -> global, column-major: (R11, R21, R31, R12, ...) [-].
    """

    position_mm: tuple[float, float, float]
    rotation: tuple[float, float, float, float, float, float, float, float, float]

    @property
    def occluded(self) -> bool:
        """True when QTM could not track the body (NaN position)."""
        return any(math.isnan(v) for v in self.position_mm)


@dataclass(frozen=True)
class QtmFrame:
    """One MoCap frame as QTM streams it.

    timestamp_us: capture time on the QTM clock [us].
    frame_number: camera frame counter [-].
    bodies: one entry per rigid body, in the order of ``GetParameters 6D``.
    drop_rate, out_of_sync_rate: 2-D drop and out-of-sync rates [per mille].
    """

    timestamp_us: int
    frame_number: int
    bodies: tuple[Body6D, ...]
    drop_rate: int = 0
    out_of_sync_rate: int = 0


def pose_to_body6d(x_m: float, y_m: float, z_m: float, yaw_rad: float) -> Body6D:
    """A planar pose as a 6D body: position in mm, rotation Rz(yaw) column-major.

    Rz = [[c, -s, 0], [s, c, 0], [0, 0, 1]] with c = cos(yaw), s = sin(yaw); column-major gives
    (c, s, 0, -s, c, 0, 0, 0, 1), so yaw = atan2(m[1], m[0]).
    x_m, y_m, z_m: position [m]; yaw_rad: heading anticlockwise from +x [rad].
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return Body6D(
        (x_m * MM_PER_M, y_m * MM_PER_M, z_m * MM_PER_M),
        (c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0),
    )


def occluded_body() -> Body6D:
    """A body QTM lost this frame: NaN position and rotation."""
    return Body6D((math.nan,) * 3, NAN9)


def encode_packet(kind: PacketType, payload: bytes = b"") -> bytes:
    """Header + payload; size = 8 + len(payload) [bytes]."""
    return HEADER.pack(HEADER.size + len(payload), int(kind)) + payload


def encode_text(kind: PacketType, text: str) -> bytes:
    """A command, error or XML packet: ASCII text with a terminating NUL."""
    return encode_packet(kind, text.encode("ascii", errors="replace") + b"\0")


def encode_command(text: str) -> bytes:
    """A command (or command response) packet."""
    return encode_text(PacketType.COMMAND, text)


def encode_error(text: str) -> bytes:
    """An error packet; the stock client raises ``QRTCommandException(text)`` on it."""
    return encode_text(PacketType.ERROR, text)


def encode_xml(text: str) -> bytes:
    """An XML packet."""
    return encode_text(PacketType.XML, text)


def encode_no_more_data() -> bytes:
    """A no-more-data packet (type 4, no payload): no measurement is running."""
    return encode_packet(PacketType.NO_MORE_DATA)


def encode_event(event: int) -> bytes:
    """An event packet: one byte event number (1 = connected, 3 = capture started, ...)."""
    return encode_packet(PacketType.EVENT, bytes((int(event) & 0xFF,)))


def decode_text(payload: bytes) -> str:
    """Text of a command/error/XML payload: up to the first NUL (optional from clients), ASCII.

    Raises ProtocolError for bytes outside ASCII.
    """
    text = payload.split(b"\0", 1)[0]
    try:
        return text.decode("ascii")
    except UnicodeDecodeError as error:
        raise ProtocolError(f"command is not ASCII: {text[:40]!r}") from error


class PacketReader:
    """Split a TCP byte stream into (type, payload) packets.

    max_bytes: largest acceptable packet size [bytes], header included. ``feed`` raises
    ProtocolError on a size field below 8 or above ``max_bytes``; the stream cannot be
    re-synchronised after that, so the caller should close the connection.
    """

    def __init__(self, max_bytes: int = MAX_INCOMING_PACKET_BYTES) -> None:
        self.max_bytes = int(max_bytes)
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        """Append ``data``; return every packet now complete, in order."""
        self._buffer += data
        packets = []
        while len(self._buffer) >= HEADER.size:
            size, kind = HEADER.unpack_from(self._buffer, 0)
            if size < HEADER.size or size > self.max_bytes:
                raise ProtocolError(
                    f"packet size {size} outside [{HEADER.size}, {self.max_bytes}] bytes"
                )
            if len(self._buffer) < size:
                break
            packets.append((kind, bytes(self._buffer[HEADER.size:size])))
            del self._buffer[:size]
        return packets
