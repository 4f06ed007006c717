"""The ``GetParameters`` XML in the layout of the client's protocol version (1.1 ... 1.25).

The root is ``QTM_Parameters_Ver_<major>.<minor>`` of the client's version. Element order is the
order in which Qualisys' C++ SDK (tag ``rt_protocol_1.25``, the generation ROS drivers vendor)
reads them: its ``CMarkup`` parser finds each child *after* the previous one, so a required
element placed before an earlier one is missed.

Rule for old versions: every element that SDK requires is sent at every version, also the ones
QTM itself added later (``External_Time_Base``, ``Processing_Actions`` and ``CalibrationTime``
came with 1.10; the SDK requires them at any version, so a 1.7 or 1.8 client finds them);
elements the SDK reads only from some version on, or not at all, follow QTM's version history:

- General: ``Frequency``, ``Capture_Time``, ``Start_On_External_Trigger``;
  ``Start_On_Trigger_NO/NC/Software`` from 1.15; ``External_Time_Base`` (10 children);
  ``Processing_Actions`` and, from 1.14, ``RealTime_Processing_Actions`` and
  ``Reprocessing_Actions`` (``PreProcessing2D`` from 1.14, ``GazeVector``/``ExportAviFile`` from
  1.12); ``EulerAngles`` from 1.21; then one ``Camera`` per camera (``CAMERAS``).
- 3D: ``AxisUpwards``, ``CalibrationTime``, ``Labels``, a ``Label`` (``Name``, ``RGBColor``;
  ``Trajectory_Type`` from 1.21) per marker; ``Bones`` from 1.13.
- 6D (from 1.4) up to 1.20: ``Bodies`` (count), per body ``Name``, ``RGBColor`` and a ``Point``
  with ``X``/``Y``/``Z`` per marker; from 1.16 an ``Euler`` block. From 1.21 per body ``Name``,
  ``Color R G B``, ``MaximumResidual``, ``MinimumMarkersInBody``, ``BoneLengthTolerance``,
  ``Filter Preset``, ``Points/Point X Y Z Virtual PhysicalId Name``, ``Data_origin``,
  ``Data_orientation``; ``Enabled`` from 1.24; the ``Euler`` block is kept.
- Analog, Force, Image, GazeVector, EyeTracker, Skeleton: the root alone (the twin has no such
  devices; the SDK's readers return "no data available").

Bodies are in data order in every layout, so ``findall('*/Body/Name')`` finds them all. The
camera system is fictitious: four Miqus M3 cameras on the corners of a 6 m x 6 m room looking
at the origin, so that drivers that read the camera settings find a plausible one.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from twin.errors import ProtocolError
from twin.qtm.markers import MarkerSet

AVAILABLE_SECTIONS = ("general", "3d", "6d")
EMPTY_SECTIONS = ("analog", "force", "image", "gazevector", "eyetracker", "skeleton",
                  "skeleton:global")
"""Sections answered with valid XML holding no data (the twin has no such devices)."""
QTM_SECTIONS = ("all", *AVAILABLE_SECTIONS, *EMPTY_SECTIONS, "calibration")
EULER_NAMES = ("Roll", "Pitch", "Yaw")
COLORS = ((255, 0, 0), (0, 0, 255), (0, 160, 0), (255, 160, 0))
TWIN_COMMENT = " khepera-twin: a simulated QTM (twin serve) "

CAMERA_MODEL = "Miqus M3"
CAMERA_SENSOR = (1824, 1088)
"""Miqus M3 sensor [pixels]; marker coordinates have 64 subpixels per pixel."""
CAMERA_HEIGHT_MM = 2500.0
CAMERA_CORNERS_MM = ((3000.0, 3000.0), (-3000.0, 3000.0), (-3000.0, -3000.0), (3000.0, -3000.0))
CAMERA_COUNT = len(CAMERA_CORNERS_MM)


@dataclass(frozen=True)
class ParameterSource:
    """What the parameters describe.

    frequency_hz: capture rate [Hz]; capture_time_s: capture length [s] (0: until Stop).
    external_trigger: a Start waits for a trigger (Start_On_External_Trigger, and the software
    trigger of 1.15+); marker_sets: the bodies in data order; external_time_base: the external
    time base is enabled (General/External_Time_Base/Enabled).
    """

    frequency_hz: float
    capture_time_s: float
    external_trigger: bool
    marker_sets: tuple[MarkerSet, ...]
    external_time_base: bool = False


def requested_sections(args: tuple[str, ...]) -> tuple[str, ...]:
    """The sections asked for (``all`` when none), duplicates dropped.

    Raises ProtocolError ``Parameters not available`` for Calibration (the twin has no cameras to
    calibrate) and ``Parse error`` for a word that is no section.
    """
    sections = args or ("all",)
    unknown = [s for s in sections if s not in QTM_SECTIONS]
    if unknown:
        raise ProtocolError(f"Parse error: unknown parameter section {' '.join(unknown)}")
    if "calibration" in sections:
        raise ProtocolError("Parameters not available: calibration (the twin's cameras are "
                            "simulated)")
    return AVAILABLE_SECTIONS if "all" in sections else tuple(dict.fromkeys(sections))


def parameters_xml(sections: tuple[str, ...], source: ParameterSource,
                   version: tuple[int, int] = (1, 25)) -> str:
    """The XML answer to ``GetParameters`` for a client speaking ``version``."""
    minor = version[1]
    root = ET.Element(f"QTM_Parameters_Ver_{version[0]}.{version[1]}")
    if "general" in sections:
        general_element(root, source, minor)
    if "3d" in sections:
        _three_d(ET.SubElement(root, "The_3D"), source, minor)
    if "6d" in sections and minor >= 4:
        _six_d(ET.SubElement(root, "The_6D"), source, minor)
    root.append(ET.Comment(TWIN_COMMENT))
    return ET.tostring(root, encoding="unicode")


def _text(parent: ET.Element, tag: str, value: object) -> ET.Element:
    element = ET.SubElement(parent, tag)
    element.text = str(value)
    return element


def _bool(value: bool) -> str:
    return "True" if value else "False"


def _children(parent: ET.Element, tag: str, values: dict[str, object]) -> ET.Element:
    element = ET.SubElement(parent, tag)
    for key, value in values.items():
        _text(element, key, value)
    return element


def general_element(root: ET.Element, source: ParameterSource, minor: int) -> ET.Element:
    """``General`` in the order the C++ SDK's ``ReadGeneralSettings`` reads it."""
    general = ET.SubElement(root, "General")
    _text(general, "Frequency", f"{source.frequency_hz:g}")
    _text(general, "Capture_Time", f"{source.capture_time_s:.3f}")
    _text(general, "Start_On_External_Trigger", _bool(source.external_trigger))
    if minor >= 15:
        _text(general, "Start_On_Trigger_NO", "False")
        _text(general, "Start_On_Trigger_NC", "False")
        _text(general, "Start_On_Trigger_Software", _bool(source.external_trigger))
    _children(general, "External_Time_Base", {
        "Enabled": _bool(source.external_time_base), "Signal_Source": "Control port",
        "Signal_Mode": "Periodic", "Frequency_Multiplier": 1, "Frequency_Divisor": 1,
        "Frequency_Tolerance": 1000, "Nominal_Frequency": "None", "Signal_Edge": "Negative",
        "Signal_Shutter_Delay": 0, "Non_Periodic_Timeout": "1.000"})
    blocks = ("Processing_Actions", "RealTime_Processing_Actions", "Reprocessing_Actions")
    for i, tag in enumerate(blocks if minor >= 14 else blocks[:1]):
        _processing(general, tag, minor, realtime=i == 1)
    if minor >= 21:
        ET.SubElement(general, "EulerAngles", First=EULER_NAMES[0], Second=EULER_NAMES[1],
                      Third=EULER_NAMES[2])
    for index in range(CAMERA_COUNT):
        _camera(general, index, source.frequency_hz, minor)
    return general


def _processing(general: ET.Element, tag: str, minor: int, realtime: bool) -> None:
    """One processing-actions block: 3D tracking and 6DOF on, everything else off."""
    values: dict[str, object] = {}
    if minor >= 14:
        values["PreProcessing2D"] = "True"
    values["Tracking"] = "3D"
    if not realtime:
        values.update(TwinSystemMerge="False", SplineFill="False")
    values.update(AIM="True", Track6DOF="True", ForceData="False")
    if minor >= 12:
        values["GazeVector"] = "False"
    if not realtime:
        values.update(ExportTSV="False", ExportC3D="False", ExportMatlabFile="False")
        if minor >= 12:
            values["ExportAviFile"] = "False"
    _children(general, tag, values)


def camera_pose(index: int) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """Position [mm] and rotation (camera -> global, row-major R11 R12 ... R33) of camera index.

    The optical axis (camera z) points from the camera at the origin; camera x is horizontal.
    """
    cx, cy = CAMERA_CORNERS_MM[index]
    position = (cx, cy, CAMERA_HEIGHT_MM)
    norm = math.sqrt(cx * cx + cy * cy + CAMERA_HEIGHT_MM ** 2)
    z = (-cx / norm, -cy / norm, -CAMERA_HEIGHT_MM / norm)
    horizontal = math.hypot(z[0], z[1])
    x = (-z[1] / horizontal, z[0] / horizontal, 0.0)
    y = (z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0])
    rows = tuple(v for i in range(3) for v in (x[i], y[i], z[i]))
    return position, rows


def _range(parent: ET.Element, tag: str, current: int, low: int, high: int) -> None:
    _children(parent, tag, {"Current": current, "Min": low, "Max": high})


def _camera(general: ET.Element, index: int, frequency_hz: float, minor: int) -> None:
    """One ``Camera`` in the order of the SDK's camera loop (exposures in us, FOV in pixels)."""
    camera = ET.SubElement(general, "Camera")
    _text(camera, "ID", index + 1)
    _text(camera, "Model", CAMERA_MODEL)
    if minor >= 10:
        _text(camera, "Underwater", "False")
    if minor >= 15:
        _text(camera, "Supports_HW_Sync", "True")
    _text(camera, "Serial", 28100 + index)
    _text(camera, "Mode", "Marker")
    if minor >= 12:
        _text(camera, "Video_Frequency", 25)
    _range(camera, "Video_Exposure", 4000, 5, 39000)
    _range(camera, "Video_Flash_Time", 0, 0, 2000)
    longest_us = max(5, min(2000, int(1e6 / frequency_hz) - 100))  # shorter than a frame
    _range(camera, "Marker_Exposure", min(200, longest_us), 5, longest_us)
    _range(camera, "Marker_Threshold", 17, 5, 900)
    position, rows = camera_pose(index)
    values: dict[str, object] = dict(zip(("X", "Y", "Z"), (f"{v:.3f}" for v in position),
                                         strict=True))
    for column in range(3):
        for row in range(3):
            values[f"Rot_{row + 1}_{column + 1}"] = f"{rows[3 * row + column]:.6f}"
    _children(camera, "Position", values)
    _text(camera, "Orientation", 0)
    width, height = CAMERA_SENSOR
    _children(camera, "Marker_Res", {"Width": width * 64, "Height": height * 64})
    _children(camera, "Video_Res", {"Width": width, "Height": height})
    fov = {"Left": 0, "Top": 0, "Right": width - 1, "Bottom": height - 1}
    _children(camera, "Marker_FOV", fov)
    _children(camera, "Video_FOV", fov)
    if minor >= 10:
        _children(camera, "Sync_Out", {"Mode": "Shutter out", "Signal_Polarity": "Negative"})
    if minor >= 15:
        _children(camera, "Sync_Out2", {"Mode": "Shutter out", "Signal_Polarity": "Negative"})
        _children(camera, "Sync_Out_MT", {"Signal_Polarity": "Negative"})
    if minor >= 16:
        lens = ET.SubElement(camera, "LensControl")
        ET.SubElement(lens, "Focus", Value="3.500000", Min="0.500000", Max="10.000000")
        ET.SubElement(lens, "Aperture", Value="4.000000", Min="2.800000", Max="16.000000")


def _rgb(index: int) -> tuple[int, int, int]:
    return COLORS[index % len(COLORS)]


def _rgb_int(rgb: tuple[int, int, int]) -> str:
    """QTM's RGBColor: the integer R + 256 G + 65536 B, as text."""
    return str(rgb[0] | rgb[1] << 8 | rgb[2] << 16)


def _three_d(three: ET.Element, source: ParameterSource, minor: int) -> None:
    _text(three, "AxisUpwards", "+Z")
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


def _six_d(six: ET.Element, source: ParameterSource, minor: int) -> None:
    if minor <= 20:
        _six_d_old(six, source)
    else:
        for i, marker_set in enumerate(source.marker_sets):
            _body_new(ET.SubElement(six, "Body"), marker_set, i, minor)
    if minor >= 16:
        euler = ET.SubElement(six, "Euler")
        for tag, name in zip(("First", "Second", "Third"), EULER_NAMES, strict=True):
            ET.SubElement(euler, tag).text = name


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
