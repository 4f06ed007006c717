"""The data components of a QTM RT data packet: names, parsing and encoding (protocol 1.1 ... 1.25).

A data packet is ``<int64 timestamp [us], uint32 frame, uint32 component count>`` and components
``<uint32 size (incl. its 8-byte header), uint32 type>``. The layouts (unchanged from 1.8, when
QTM dropped the 64-bit floats and the padding, to 1.25; stock client ``qtm_rt/packet.py``):

- 3D (1), 3DRes (9): ``<uint32 n, int16 drop, int16 out-of-sync>``, per labelled marker 3 float32
  [mm] (+ float32 residual [mm]); an occluded labelled marker is NaN.
- 3DNoLabels (2), 3DNoLabelsRes (10): the same header, per *visible* marker 3 float32 [mm],
  uint32 id (+ float32 residual).
- 6D (5), 6DRes (11): ``<int32 n, int16, int16>``, per body 3 float32 [mm], 9 float32 rotation
  (column-major) (+ float32 residual [mm]).
- 6DEuler (6), 6DEulerRes (12): per body 3 float32 [mm], 3 float32 Euler angles [deg] (+ residual).

Before 1.8 (protocol 1.1 ... 1.7, the layouts Qualisys' C++ SDK still decodes in ``RTPacket.cpp``)
every coordinate and angle is a float64 and every record is padded to 8 bytes; the 8-byte
component header and the ``<uint32 n, 4 bytes>`` count block are unchanged (the 4 bytes carry the
2-D drop and out-of-sync rates from 1.3 on; the twin's are 0, the same bytes as the padding):

- 3D: per marker 3 float64 (24 B); 3DRes: 3 float64, float32 residual, 4 pad (32 B).
- 3DNoLabels: 3 float64, uint32 id, 4 pad (32 B); 3DNoLabelsRes: 3 float64, uint32 id, float32
  residual (32 B).
- 6D: 3 float64 position, 9 float64 rotation (96 B); 6DRes: + float32 residual, 4 pad (104 B).
- 6DEuler: 6 float64 (48 B); 6DEulerRes: + float32 residual, 4 pad (56 B).

A client's layout travels with its component tuple: ``legacy_components(components)`` prefixes
the word ``LEGACY_LAYOUT`` so that a server caching one packet per component tuple keeps the two
layouts apart; ``encode_data`` reads it.

Euler angles are QTM's default ("Qualisys standard": roll about x, then pitch about the new y, then
yaw about the newest z), R = Rx(roll) Ry(pitch) Rz(yaw), so pitch = asin(R13), roll = atan2(-R23,
R33), yaw = atan2(-R12, R11), in degrees in (-180, 180]. For the planar robot roll = pitch = 0 and
yaw is the heading.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

from twin.errors import ProtocolError
from twin.qtm.markers import MarkerFrame
from twin.qtm.protocol import (
    COMPONENT_HEADER,
    FRAME_HEADER,
    SIXD_HEADER,
    Body6D,
    PacketType,
    QtmFrame,
    encode_packet,
)

COMPONENT_TYPES = {
    "3d": 1, "3dnolabels": 2, "6d": 5, "6deuler": 6, "3dres": 9, "3dnolabelsres": 10,
    "6dres": 11, "6deulerres": 12,
}
"""The components the twin streams, with their type numbers."""

SUPPORTED_COMPONENTS = ("3d", "3dres", "3dnolabels", "3dnolabelsres", "6d", "6dres", "6deuler",
                        "6deulerres")
DISPLAY_NAMES = {"3d": "3D", "3dres": "3DRes", "3dnolabels": "3DNoLabels",
                 "3dnolabelsres": "3DNoLabelsRes", "6d": "6D", "6dres": "6DRes",
                 "6deuler": "6DEuler", "6deulerres": "6DEulerRes"}
UNSUPPORTED_COMPONENTS = ("2d", "2dlin", "analog", "analogsingle", "force", "forcesingle",
                          "gazevector", "eyetracker", "image", "timecode", "skeleton",
                          "skeleton:global")
"""QTM components the twin has no data for: refused with an error packet."""

THREED_HEADER = struct.Struct("<Ihh")
MARKER = struct.Struct("<3f")
MARKER_RES = struct.Struct("<4f")
MARKER_NOLABEL = struct.Struct("<3fI")
MARKER_NOLABEL_RES = struct.Struct("<3fIf")
BODY_6D = struct.Struct("<12f")
BODY_6D_RES = struct.Struct("<13f")
BODY_EULER = struct.Struct("<6f")
BODY_EULER_RES = struct.Struct("<7f")

LEGACY_LAYOUT = "layout:1.7"
"""First word of a component tuple encoded in the pre-1.8 layout (float64, padded records)."""
LEGACY_BEFORE = (1, 8)
"""Protocol versions below this one get the pre-1.8 layout."""

OLD_MARKER = struct.Struct("<3d")
OLD_MARKER_RES = struct.Struct("<3df4x")
OLD_MARKER_NOLABEL = struct.Struct("<3dI4x")
OLD_MARKER_NOLABEL_RES = struct.Struct("<3dIf")
OLD_BODY_6D = struct.Struct("<12d")
OLD_BODY_6D_RES = struct.Struct("<12df4x")
OLD_BODY_EULER = struct.Struct("<6d")
OLD_BODY_EULER_RES = struct.Struct("<6df4x")

_LAYOUTS = {
    False: {"3d": MARKER, "3dres": MARKER_RES, "3dnolabels": MARKER_NOLABEL,
            "3dnolabelsres": MARKER_NOLABEL_RES, "6d": BODY_6D, "6dres": BODY_6D_RES,
            "6deuler": BODY_EULER, "6deulerres": BODY_EULER_RES},
    True: {"3d": OLD_MARKER, "3dres": OLD_MARKER_RES, "3dnolabels": OLD_MARKER_NOLABEL,
           "3dnolabelsres": OLD_MARKER_NOLABEL_RES, "6d": OLD_BODY_6D, "6dres": OLD_BODY_6D_RES,
           "6deuler": OLD_BODY_EULER, "6deulerres": OLD_BODY_EULER_RES},
}
"""Record layout of each component: protocol >= 1.8 (False) and 1.1 ... 1.7 (True)."""


def record_struct(kind: str, version: tuple[int, int]) -> struct.Struct:
    """The per-marker / per-body record of component ``kind`` at protocol ``version``."""
    return _LAYOUTS[version < LEGACY_BEFORE][kind]


def legacy_components(components: tuple[str, ...], version: tuple[int, int]) -> tuple[str, ...]:
    """``components`` as a client of ``version`` gets them (``LEGACY_LAYOUT`` first below 1.8)."""
    plain = tuple(c for c in components if c != LEGACY_LAYOUT)
    return (LEGACY_LAYOUT, *plain) if version < LEGACY_BEFORE else plain


def available_text() -> str:
    return ", ".join(DISPLAY_NAMES[c] for c in SUPPORTED_COMPONENTS)


def is_component_word(word: str) -> bool:
    """True for any QTM component name (``analog:1,2`` style channel lists included)."""
    base = word.split(":", 1)[0]
    return word in COMPONENT_TYPES or word == "all" or word in UNSUPPORTED_COMPONENTS or (
        base in ("analog", "analogsingle"))


def parse_components(words: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Lower-case component words -> supported components, in request order, duplicates dropped.

    ``All`` means every component the twin has. Raises ProtocolError naming an unsupported one.
    """
    chosen: list[str] = []
    for word in words:
        names = SUPPORTED_COMPONENTS if word == "all" else (word,)
        for name in names:
            if name not in COMPONENT_TYPES:
                raise ProtocolError(f"component {word} is not available; the twin streams "
                                    f"{available_text()}")
            if name not in chosen:
                chosen.append(name)
    if not chosen:
        raise ProtocolError(f"a component is needed ({available_text()})")
    return tuple(chosen)


def euler_deg(rotation: tuple[float, ...]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [deg] of a column-major rotation matrix, R = Rx Ry Rz; NaN stays NaN."""
    r11, r12, r13 = rotation[0], rotation[3], rotation[6]
    r23, r33 = rotation[7], rotation[8]
    if any(math.isnan(v) for v in (r11, r12, r13, r23, r33)):
        return (math.nan,) * 3
    pitch = math.asin(max(-1.0, min(1.0, r13)))
    return (math.degrees(math.atan2(-r23, r33)), math.degrees(pitch),
            math.degrees(math.atan2(-r12, r11)))


def _component(kind: str, body: bytes) -> bytes:
    return COMPONENT_HEADER.pack(COMPONENT_HEADER.size + len(body), COMPONENT_TYPES[kind]) + body


def _encode_3d(kind: str, frame: QtmFrame, markers: MarkerFrame, legacy: bool) -> bytes:
    head = (frame.drop_rate, frame.out_of_sync_rate)
    record = _LAYOUTS[legacy][kind]
    if kind in ("3d", "3dres"):
        rows = [record.pack(*p) if kind == "3d" else record.pack(*p, r)
                for p, r in zip(markers.positions_mm, markers.residuals_mm, strict=True)]
    else:
        rows = [record.pack(*markers.positions_mm[i], i + 1) if kind == "3dnolabels"
                else record.pack(*markers.positions_mm[i], i + 1, markers.residuals_mm[i])
                for i in markers.visible]
    return _component(kind, THREED_HEADER.pack(len(rows), *head) + b"".join(rows))


def _encode_6d(kind: str, frame: QtmFrame, residuals: tuple[float, ...]) -> bytes:
    rows = []
    for body, residual in zip(frame.bodies, residuals, strict=True):
        rows.append(_body_row(kind, body, residual))
    head = SIXD_HEADER.pack(len(frame.bodies), frame.drop_rate, frame.out_of_sync_rate)
    return _component(kind, head + b"".join(rows))


def _body_row(kind: str, body: Body6D, residual: float) -> bytes:
    if kind == "6d":
        return BODY_6D.pack(*body.position_mm, *body.rotation)
    if kind == "6dres":
        return BODY_6D_RES.pack(*body.position_mm, *body.rotation, residual)
    angles = euler_deg(body.rotation)
    if kind == "6deuler":
        return BODY_EULER.pack(*body.position_mm, *angles)
    return BODY_EULER_RES.pack(*body.position_mm, *angles, residual)


def _encode_6d_legacy(kind: str, frame: QtmFrame, residuals: tuple[float, ...]) -> bytes:
    """The 6D components in the pre-1.8 layout (float64 values, records padded to 8 bytes)."""
    record = _LAYOUTS[True][kind]
    rows = []
    for body, residual in zip(frame.bodies, residuals, strict=True):
        values = ((*body.position_mm, *body.rotation) if kind in ("6d", "6dres")
                  else (*body.position_mm, *euler_deg(body.rotation)))
        rows.append(record.pack(*values, residual) if kind.endswith("res")
                    else record.pack(*values))
    head = SIXD_HEADER.pack(len(frame.bodies), frame.drop_rate, frame.out_of_sync_rate)
    return _component(kind, head + b"".join(rows))


def encode_data(frame: QtmFrame, components: tuple[str, ...] = ("6d",),
                markers: Callable[[], MarkerFrame] | None = None) -> bytes:
    """A complete data packet of ``frame`` holding ``components`` in the order asked (by
    default the plain 6D packet): the one encoder of a data packet, the one the server sends.

    components: as ``legacy_components`` gives them (a leading ``LEGACY_LAYOUT``: pre-1.8 layout).
    markers: returns the frame's markers; called only for 3D components and residuals, and
        needed only for them (``ValueError`` naming the component otherwise).
    """
    legacy = bool(components) and components[0] == LEGACY_LAYOUT
    six_d = _encode_6d_legacy if legacy else _encode_6d
    kinds = components[1:] if legacy else components
    needy = [kind for kind in kinds if kind.startswith("3d") or kind.endswith("res")]
    if needy and markers is None:
        raise ValueError(f"component {needy[0]} needs the frame's markers (markers=None)")
    parts = []
    for kind in kinds:
        if kind.startswith("3d"):
            parts.append(_encode_3d(kind, frame, markers(), legacy))
        elif kind.endswith("res"):
            parts.append(six_d(kind, frame, markers().body_residuals_mm))
        else:
            parts.append(six_d(kind, frame, (math.nan,) * len(frame.bodies)))
    header = FRAME_HEADER.pack(frame.timestamp_us, frame.frame_number, len(parts))
    return encode_packet(PacketType.DATA, header + b"".join(parts))
