"""``Save <file>``: the captured 6D data as a QTM-style TSV export (``<name>_6d.tsv``).

The layout follows QTM's "Export to TSV" of 6DOF data: a header of ``KEY<TAB>value`` lines, then
one row per captured frame. Header keys: ``NO_OF_FRAMES``, ``NO_OF_CAMERAS`` (0: simulated),
``NO_OF_BODIES``, ``FREQUENCY`` [Hz], ``NO_OF_ANALOG`` 0, ``ANALOG_FREQUENCY`` 0,
``DESCRIPTION``, ``TIME_STAMP`` (wall-clock time of the capture start and its time on the capture
clock [s]), ``DATA_INCLUDED 6D``, ``BODY_NAMES``, ``TRANSLATION_ORIGIN Global``,
``ROTATION_ORIGIN Global``, one ``EVENT<TAB>label<TAB>frame<TAB>time`` line per ``SetQTMEvent``.
Columns: ``Frame`` (1 = first captured frame), ``Time`` [s] since the capture start, then per body
``<body> X``, ``Y``, ``Z`` [mm], ``Roll``, ``Pitch``, ``Yaw`` [deg], ``Residual`` [mm] and
``Rot[0]`` ... ``Rot[8]`` (the rotation matrix, column-major as in the RT stream). A lost body is
``NaN`` in every column, as QTM writes a gap.

A client's name is checked before anything is written (``check_name``): it must be a plain base
name - no path separators (``/``, ``\\``), no drive (``C:``), no leading dot, no control
characters, at most ``MAX_NAME`` characters - and is refused with an error packet otherwise, so a
client never writes outside the save folder and never creates a hidden file. An existing file is
never overwritten unless ``Overwrite`` is given: a counter ``_1``, ``_2`` ... is added instead,
as QTM does.

``GetCaptureC3D`` sends the newest capture as a C3D file (``c3d_bytes``, written with the ``c3d``
package): one point per labelled marker of every body (QTM's labels ``<body> - 1`` ...), placed
by the frame's 6D pose on the body's marker offsets (``markers.MarkerSet``) - the pose already
carries the 6D noise; the extra per-marker noise of the RT 3D stream is not redrawn - with
residual 0 for a seen marker and -1 (C3D's "invalid") for a lost body; point rate = the capture
frequency, millimetres, float storage, no analog channels (a capture without frames gives one
all-invalid frame: a C3D file holds at least one).
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import c3d
import numpy as np

from twin.errors import ProtocolError
from twin.qtm.components import euler_deg
from twin.qtm.markers import MarkerSet
from twin.qtm.protocol import Body6D

MAX_NAME = 200
"""Longest ``Save`` name a client may give [characters]: the export adds up to 14 (``_<n>_6d.tsv``)
and common file systems stop at 255 bytes."""


@dataclass
class Capture:
    """Frames of one capture: (frame number, timestamp [us], bodies, body residuals [mm])."""

    frequency_hz: float
    body_names: tuple[str, ...]
    started_wall: float = field(default_factory=time.time)
    frames: list[tuple[int, int, tuple[Body6D, ...], tuple[float, ...]]] = field(
        default_factory=list)
    events: list[tuple[str, int, int]] = field(default_factory=list)

    def add(self, number: int, stamp_us: int, bodies: tuple[Body6D, ...],
            residuals: tuple[float, ...]) -> None:
        self.frames.append((number, stamp_us, bodies, residuals))

    def mark(self, label: str) -> None:
        """A ``SetQTMEvent`` at the newest captured frame."""
        number, stamp = (self.frames[-1][0], self.frames[-1][1]) if self.frames else (0, 0)
        self.events.append((label, number, stamp))


def check_name(requested: str) -> str:
    """The stem a ``Save`` name gives (``.qtm`` dropped); ProtocolError naming the rule broken."""
    name = requested.strip().strip('"')
    if len(name) > MAX_NAME:
        raise ProtocolError(f"Invalid file name: {len(name)} characters, at most {MAX_NAME}")
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        raise ProtocolError(f"Invalid file name {name!r}: control characters are not allowed")
    if any(sep in name for sep in ("/", "\\", ":")):
        raise ProtocolError(f"Invalid file name {name!r}: a base name without folders or drive "
                            "is needed (the twin saves into its save folder)")
    if name.startswith("."):
        raise ProtocolError(f"Invalid file name {name!r}: it must not start with a dot")
    stem = name[:-4] if name.lower().endswith(".qtm") else name
    if not stem:
        raise ProtocolError(f"Invalid file name {name!r}: empty")
    return stem


def target_path(folder: Path, requested: str, overwrite: bool) -> Path:
    """Where ``Save requested`` writes: ``folder/<stem>_6d.tsv``, with a counter if needed.

    Raises ProtocolError (sent to the client as an error packet) for a name ``check_name``
    refuses.
    """
    stem = check_name(requested)
    path = folder / f"{stem}_6d.tsv"
    counter = 0
    while path.exists() and not overwrite:
        counter += 1
        path = folder / f"{stem}_{counter}_6d.tsv"
    return path


def _cell(value: float) -> str:
    return "NaN" if math.isnan(value) else f"{value:.3f}"


def write_tsv(capture: Capture, path: Path) -> Path:
    """Write the capture as a 6D TSV export; returns the path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    first_number, first_stamp = ((capture.frames[0][0], capture.frames[0][1]) if capture.frames
                                 else (0, 0))
    wall = time.strftime("%Y-%m-%d, %H:%M:%S", time.localtime(capture.started_wall))
    lines = [
        f"NO_OF_FRAMES\t{len(capture.frames)}", "NO_OF_CAMERAS\t0",
        f"NO_OF_BODIES\t{len(capture.body_names)}", f"FREQUENCY\t{capture.frequency_hz:g}",
        "NO_OF_ANALOG\t0", "ANALOG_FREQUENCY\t0", "DESCRIPTION\tkhepera-twin capture",
        f"TIME_STAMP\t{wall}\t{first_stamp / 1e6:.3f}", "DATA_INCLUDED\t6D",
        "BODY_NAMES\t" + "\t".join(capture.body_names),
        "TRANSLATION_ORIGIN\t" + "\t".join("Global" for _ in capture.body_names),
        "ROTATION_ORIGIN\t" + "\t".join("Global" for _ in capture.body_names),
    ]
    for label, number, stamp in capture.events:
        lines.append(f"EVENT\t{label}\t{number - first_number + 1}\t"
                     f"{(stamp - first_stamp) / 1e6:.3f}")
    columns = ["Frame", "Time"]
    for name in capture.body_names:
        columns += [f"{name} X", "Y", "Z", "Roll", "Pitch", "Yaw", "Residual",
                    *(f"Rot[{i}]" for i in range(9))]
    lines.append("\t".join(columns))
    for number, stamp, bodies, residuals in capture.frames:
        row = [str(number - first_number + 1), f"{(stamp - first_stamp) / 1e6:.5f}"]
        for body, residual in zip(bodies, residuals, strict=True):
            values = (*body.position_mm, *euler_deg(body.rotation), residual)
            row += [_cell(v) for v in values]
            row += ["NaN" if math.isnan(v) else f"{v:.6f}" for v in body.rotation]
        lines.append("\t".join(row))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def c3d_bytes(capture: Capture, marker_sets: tuple[MarkerSet, ...]) -> bytes:
    """The capture as a C3D file: the labelled markers of every body per frame [mm]."""
    writer = c3d.Writer(point_rate=float(capture.frequency_hz), analog_rate=0.0)
    labels = [label for s in marker_sets for label in s.labels]
    for _number, _stamp, bodies, _residuals in capture.frames:
        writer.add_frames([(_frame_points(bodies, marker_sets), np.zeros((0, 0)))])
    if not capture.frames:
        writer.add_frames([(np.full((len(labels), 5), -1.0), np.zeros((0, 0)))])
    writer.set_point_labels(labels)
    buffer = io.BytesIO()
    writer.write(buffer)
    return buffer.getvalue()


def _frame_points(bodies: tuple[Body6D, ...], marker_sets: tuple[MarkerSet, ...]) -> np.ndarray:
    """Rows (x, y, z [mm], residual, camera mask) per marker; residual -1 when the body is lost."""
    rows = []
    for body, marker_set in zip(bodies, marker_sets, strict=True):
        m, p = body.rotation, body.position_mm
        for offset in marker_set.offsets_mm:
            if body.occluded:
                rows.append((0.0, 0.0, 0.0, -1.0, 0.0))
                continue
            xyz = [p[i] + m[i] * offset[0] + m[3 + i] * offset[1] + m[6 + i] * offset[2]
                   for i in range(3)]
            rows.append((*xyz, 0.0, 0.0))
    return np.asarray(rows, dtype=float)
