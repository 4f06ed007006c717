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

A file name is reduced to its base name (no directories: a client never writes outside the save
folder); an existing file is never overwritten unless ``Overwrite`` is given: a counter
``_1``, ``_2`` ... is added instead, as QTM does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path, PureWindowsPath

from twin.qtm.components import euler_deg
from twin.qtm.protocol import Body6D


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


def target_path(folder: Path, requested: str, overwrite: bool) -> Path:
    """Where ``Save requested`` writes: ``folder/<stem>_6d.tsv``, with a counter if needed."""
    name = PureWindowsPath(requested.strip().strip('"')).name  # drops C:\\ and / directories
    stem = name[:-4] if name.lower().endswith(".qtm") else name
    stem = stem or "measurement"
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
