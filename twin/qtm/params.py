"""The ``GetParameters`` XML in the layout of the protocol version a client asked for.

The root is ``QTM_Parameters_Ver_<major>.<minor>`` of the client's version. What differs:

- General: ``Frequency``, ``Capture_Time``, ``Start_On_External_Trigger`` always;
  ``Start_On_Trigger_NO/NC/Software`` from 1.15; ``EulerAngles First/Second/Third`` from 1.21.
- 3D: ``AxisUpwards``, ``Labels`` and a ``Label`` (``Name``, ``RGBColor``) per marker always;
  ``CalibrationTime`` from 1.10; ``Bones`` from 1.13; ``Label/Trajectory_Type`` from 1.21.
- 6D up to 1.20 (what Qualisys' C++ SDK parses below minor 21): ``Bodies`` (count), per body
  ``Name``, ``RGBColor`` and a ``Point`` with ``X``/``Y``/``Z`` children per marker; from 1.16 an
  ``Euler`` block (``First``/``Second``/``Third``).
- 6D from 1.21: per body ``Name``, ``Color R G B``, ``MaximumResidual``, ``MinimumMarkersInBody``,
  ``BoneLengthTolerance``, ``Filter Preset``, ``Points/Point X Y Z Virtual PhysicalId Name``,
  ``Data_origin``, ``Data_orientation``; ``Enabled`` from 1.24; the ``Euler`` block is kept.

Bodies are in data order in every layout, so ``findall('*/Body/Name')`` finds them all.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

from twin.errors import ProtocolError
from twin.qtm.markers import MarkerSet

AVAILABLE_SECTIONS = ("general", "3d", "6d")
QTM_SECTIONS = ("all", "general", "3d", "6d", "analog", "force", "gazevector", "eyetracker",
                "image", "skeleton", "skeleton:global", "calibration")
EULER_NAMES = ("Roll", "Pitch", "Yaw")
COLORS = ((255, 0, 0), (0, 0, 255), (0, 160, 0), (255, 160, 0))


@dataclass(frozen=True)
class ParameterSource:
    """What the parameters describe: frequency [Hz], capture time [s], trigger, marker sets."""

    frequency_hz: float
    capture_time_s: float
    external_trigger: bool
    marker_sets: tuple[MarkerSet, ...]


def requested_sections(args: tuple[str, ...]) -> tuple[str, ...]:
    """The sections asked for (``all`` when none); ProtocolError for one the twin does not have."""
    sections = args or ("all",)
    missing = [s for s in sections if s not in ("all", *AVAILABLE_SECTIONS)]
    if missing:
        known = [s for s in missing if s in QTM_SECTIONS]
        what = " ".join(missing)
        if len(known) == len(missing):
            raise ProtocolError(f"Parameters not available: {what} (the twin has General, 3D, "
                                "6D)")
        raise ProtocolError(f"Parse error: unknown parameter section {what}")
    return AVAILABLE_SECTIONS if "all" in sections else tuple(dict.fromkeys(sections))


def parameters_xml(sections: tuple[str, ...], source: ParameterSource,
                   version: tuple[int, int] = (1, 25)) -> str:
    """The XML answer to ``GetParameters`` for a client speaking ``version``."""
    minor = version[1]
    root = ET.Element(f"QTM_Parameters_Ver_{version[0]}.{version[1]}")
    if "general" in sections:
        _general(ET.SubElement(root, "General"), source, minor)
    if "3d" in sections:
        _three_d(ET.SubElement(root, "The_3D"), source, minor)
    if "6d" in sections:
        six = ET.SubElement(root, "The_6D")
        if minor <= 20:
            _six_d_old(six, source)
        else:
            for i, marker_set in enumerate(source.marker_sets):
                _body_new(ET.SubElement(six, "Body"), marker_set, i, minor)
        if minor >= 16:
            euler = ET.SubElement(six, "Euler")
            for tag, name in zip(("First", "Second", "Third"), EULER_NAMES, strict=True):
                ET.SubElement(euler, tag).text = name
    return ET.tostring(root, encoding="unicode")


def _text(parent: ET.Element, tag: str, value: object) -> ET.Element:
    element = ET.SubElement(parent, tag)
    element.text = str(value)
    return element


def _general(general: ET.Element, source: ParameterSource, minor: int) -> None:
    _text(general, "Frequency", f"{source.frequency_hz:g}")
    _text(general, "Capture_Time", f"{source.capture_time_s:g}")
    trigger = "True" if source.external_trigger else "False"
    _text(general, "Start_On_External_Trigger", trigger)
    if minor >= 15:
        _text(general, "Start_On_Trigger_NO", "False")
        _text(general, "Start_On_Trigger_NC", "False")
        _text(general, "Start_On_Trigger_Software", trigger)
    if minor >= 21:
        ET.SubElement(general, "EulerAngles", First=EULER_NAMES[0], Second=EULER_NAMES[1],
                      Third=EULER_NAMES[2])


def _rgb(index: int) -> tuple[int, int, int]:
    return COLORS[index % len(COLORS)]


def _rgb_int(rgb: tuple[int, int, int]) -> str:
    """QTM's RGBColor: the integer R + 256 G + 65536 B, as text."""
    return str(rgb[0] | rgb[1] << 8 | rgb[2] << 16)


def _three_d(three: ET.Element, source: ParameterSource, minor: int) -> None:
    _text(three, "AxisUpwards", "+Z")
    if minor >= 10:
        _text(three, "CalibrationTime", "2026-01-01 00:00:00")
    labels = [(label, i) for i, s in enumerate(source.marker_sets) for label in s.labels]
    _text(three, "Labels", len(labels))
    for label, body in labels:
        element = ET.SubElement(three, "Label")
        _text(element, "Name", label)
        _text(element, "RGBColor", _rgb_int(_rgb(body)))
        if minor >= 21:
            _text(element, "Trajectory_Type", "Measured")
    if minor >= 13:
        ET.SubElement(three, "Bones")


def _six_d_old(six: ET.Element, source: ParameterSource) -> None:
    _text(six, "Bodies", len(source.marker_sets))
    for i, marker_set in enumerate(source.marker_sets):
        body = ET.SubElement(six, "Body")
        _text(body, "Name", marker_set.body)
        _text(body, "RGBColor", _rgb_int(_rgb(i)))
        for x, y, z in marker_set.offsets_mm:
            point = ET.SubElement(body, "Point")
            _text(point, "X", f"{x:.6f}")
            _text(point, "Y", f"{y:.6f}")
            _text(point, "Z", f"{z:.6f}")


def _body_new(body: ET.Element, marker_set: MarkerSet, index: int, minor: int) -> None:
    _text(body, "Name", marker_set.body)
    if minor >= 24:
        _text(body, "Enabled", "true")
    r, g, b = _rgb(index)
    ET.SubElement(body, "Color", R=str(r), G=str(g), B=str(b))
    _text(body, "MaximumResidual", "10.000000")
    _text(body, "MinimumMarkersInBody", 3)
    _text(body, "BoneLengthTolerance", "5.000000")
    ET.SubElement(body, "Filter", Preset="No filter")
    points = ET.SubElement(body, "Points")
    for (x, y, z), label in zip(marker_set.offsets_mm, marker_set.labels, strict=True):
        ET.SubElement(points, "Point", X=f"{x:.6f}", Y=f"{y:.6f}", Z=f"{z:.6f}", Virtual="0",
                      PhysicalId="0", Name=label)
    _text(body, "Data_origin", 0).attrib.update(X="0.000000", Y="0.000000", Z="0.000000",
                                                Relative_body="0")
    orientation = _text(body, "Data_orientation", 0)
    for row in range(3):
        for col in range(3):
            orientation.set(f"R{row + 1}{col + 1}", "1.000000" if row == col else "0.000000")
    orientation.set("Relative_body", "0")
