"""A lab run folder read back for a replay: its scenario, commands, wheel readings and frames.

Times are on the lab runner's clock [s since the loop's t0] (``twin.lab.lab_log``). Derived
here, with no model parameter:

- an ``E`` reading's instant: the midpoint of its send and receive times (the robot read the
  wheels somewhere in the round trip; the midpoint is exact for a symmetric link);
- a frame's capture instant, up to the MoCap latency L_m: QTM's timestamps are exact capture
  intervals on QTM's clock, so capture = stamp + median(recv - stamp) - L_m
  (``capture_s(mocap_latency_s)``).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.errors import ScenarioFileError
from twin.lab.lab_log import FRAMES_CSV, TICKS_CSV, WHEELS_CSV
from twin.robot.hardware import SPEED_UNIT_MPS
from twin.scenario import Scenario, apply_overrides, parse_overrides, validate
from twin.scenario.toml_io import read_toml

SCENARIO_TOML = "scenario.toml"
MIN_TICKS = 50
"""A run shorter than this many ticks has too little to replay."""


def _cell(path: Path, line: int, column: str, text: str | None, optional: bool) -> float:
    """One CSV cell as a float; an empty cell is NaN only where ``optional``."""
    if text in ("", None):
        if optional:
            return math.nan
        raise ScenarioFileError(str(path), f"line {line}: {column} is empty: every row needs it")
    try:
        value = float(text)
    except ValueError:
        raise ScenarioFileError(str(path), f"line {line}: {column} = {text!r}: must be a "
                                "number") from None
    if not math.isfinite(value) and not optional:
        raise ScenarioFileError(str(path), f"line {line}: {column} = {text!r}: must be finite")
    return value


def _read_csv(path: Path, columns: tuple[str, ...],
              optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The columns of a lab log as float arrays. A row with a missing, empty (unless the
    column is ``optional``: an occluded frame's pose) or non-numeric cell is refused with its
    line number."""
    if not path.is_file():
        raise ScenarioFileError(str(path), "missing: not a lab run folder of `twin lab` (it "
                                "writes ticks.csv, wheels.csv and frames.csv)")
    try:
        with path.open(encoding="utf-8", newline="") as handle:
            reader = csv.DictReader(handle)
            missing = [c for c in columns if c not in (reader.fieldnames or ())]
            if missing:
                raise ScenarioFileError(str(path), f"no column(s) {', '.join(missing)}")
            width = len(reader.fieldnames or ())
            rows = []
            for row in reader:
                extra = row.get(None)  # type: ignore[call-overload]
                if extra or any(row[c] is None for c in reader.fieldnames or ()):
                    raise ScenarioFileError(str(path), f"line {reader.line_num}: "
                                            f"{width} fields expected (the header's)")
                rows.append([_cell(path, reader.line_num, c, row[c], c in optional)
                             for c in columns])
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise ScenarioFileError(str(path), f"unreadable: {error}") from None
    table = np.array(rows, dtype=np.float64).reshape(-1, len(columns))
    return {c: table[:, i] for i, c in enumerate(columns)}


def _increasing(path: Path, column: str, values: np.ndarray, strict: bool = False) -> None:
    """Rows in time order (the logger appends them so): else the first offending line."""
    step = np.diff(values)
    bad = np.flatnonzero(step <= 0 if strict else step < 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ScenarioFileError(str(path), f"line {i + 2}: {column} = {values[i]:g} after "
                                f"{values[i - 1]:g}: rows must be in time order (the lab "
                                "logger writes them so; a shuffled or edited log cannot be "
                                "replayed)")


LATE_S = 10.0
"""How far past the scenario's duration a command may have been sent [s] (a lab run ends at
its duration; a stalled last tick may be late)."""


def _within_run(folder: Path, raw: dict, send_s: np.ndarray) -> None:
    duration = raw.get("duration_s")
    if isinstance(duration, int | float) and send_s[-1] > duration + LATE_S:
        raise ScenarioFileError(str(folder / TICKS_CSV), f"send_s = {send_s[-1]:g} s: after "
                                f"the run's duration_s = {duration:g} s + {LATE_S:g} s")
    if send_s[0] < -LATE_S:
        raise ScenarioFileError(str(folder / TICKS_CSV), f"send_s = {send_s[0]:g} s: before "
                                "the loop's start")


def content_hash(folder: Path) -> str:
    """SHA-256 over the three replay logs' bytes: the same run under another path has the
    same hash."""
    digest = hashlib.sha256()
    for name in (TICKS_CSV, WHEELS_CSV, FRAMES_CSV):
        digest.update(name.encode())
        digest.update((folder / name).read_bytes())
    return digest.hexdigest()


@dataclass(frozen=True)
class LabRun:
    """One lab run's replay data (arrays, SI units, runner clock [s]).

    command_send_s, command_left_mps, command_right_mps: every tick's wheel command (nominal rim
      speeds, units x 0.6781 mm/s) and when it was sent;
    reading_s, reading_left_mps, reading_right_mps: ``E`` readings at their instants;
      reading_rtt_s: their round trips [s];
    frame_recv_s, frame_stamp_s, frame_x_m, frame_y_m, frame_yaw_rad: valid frames since t0;
    end_s: the last command's send time.
    """

    path: Path
    raw_scenario: dict
    command_send_s: np.ndarray
    command_left_mps: np.ndarray
    command_right_mps: np.ndarray
    reading_s: np.ndarray
    reading_rtt_s: np.ndarray
    reading_send_s: np.ndarray
    reading_left_mps: np.ndarray
    reading_right_mps: np.ndarray
    frame_recv_s: np.ndarray
    frame_stamp_s: np.ndarray
    frame_x_m: np.ndarray
    frame_y_m: np.ndarray
    frame_yaw_rad: np.ndarray
    digest: str = ""
    """``content_hash`` of the run's logs (a held-out part keeps its run's)."""

    @property
    def end_s(self) -> float:
        return float(self.command_send_s[-1])

    def capture_s(self, mocap_latency_s: float) -> np.ndarray:
        """Capture instants of the frames on the runner's clock, for MoCap latency L_m [s]."""
        offset = float(np.median(self.frame_recv_s - self.frame_stamp_s))
        return self.frame_stamp_s + offset - mocap_latency_s


def load_lab_run(path: str | Path) -> LabRun:
    """Read a ``twin lab`` / ``twin dryrun`` run folder; ``ScenarioFileError`` names what is
    missing or unreadable."""
    folder = Path(path)
    if not folder.is_dir():
        raise ScenarioFileError(str(folder), "not a folder (give a lab run folder)")
    raw = read_toml(folder / SCENARIO_TOML)
    ticks = _read_csv(folder / TICKS_CSV, ("send_s", "left_units", "right_units"))
    wheels = _read_csv(folder / WHEELS_CSV, ("send_s", "recv_s", "left_units", "right_units"))
    frames = _read_csv(folder / FRAMES_CSV, ("recv_s", "stamp_s", "x_m", "y_m", "yaw_rad",
                                             "valid"), optional=("x_m", "y_m", "yaw_rad"))
    if ticks["send_s"].size < MIN_TICKS:
        raise ScenarioFileError(str(folder / TICKS_CSV),
                                f"{ticks['send_s'].size} ticks: a replay needs >= {MIN_TICKS}")
    _increasing(folder / TICKS_CSV, "send_s", ticks["send_s"])
    _increasing(folder / FRAMES_CSV, "recv_s", frames["recv_s"])
    _increasing(folder / FRAMES_CSV, "stamp_s", frames["stamp_s"])
    rtt = wheels["recv_s"] - wheels["send_s"]
    if np.any(rtt < 0):
        i = int(np.flatnonzero(rtt < 0)[0])
        raise ScenarioFileError(str(folder / WHEELS_CSV), f"line {i + 2}: recv_s < send_s")
    keep = (frames["valid"] == 1) & (frames["recv_s"] >= 0.0) & np.isfinite(frames["x_m"])
    for name, count, need in ((WHEELS_CSV, wheels["send_s"].size, "E readings"),
                              (FRAMES_CSV, int(keep.sum()), "valid frames since the start")):
        if count < 2:
            raise ScenarioFileError(str(folder / name), f"{count} {need}: a replay needs "
                                    "at least 2 (a header-only log cannot be replayed)")
    _increasing(folder / WHEELS_CSV, "send_s", wheels["send_s"])
    _within_run(folder, raw, ticks["send_s"])
    return LabRun(
        path=folder,
        raw_scenario=raw,
        command_send_s=ticks["send_s"],
        command_left_mps=ticks["left_units"] * SPEED_UNIT_MPS,
        command_right_mps=ticks["right_units"] * SPEED_UNIT_MPS,
        reading_s=0.5 * (wheels["send_s"] + wheels["recv_s"]),
        reading_rtt_s=wheels["recv_s"] - wheels["send_s"],
        reading_send_s=wheels["send_s"],
        reading_left_mps=wheels["left_units"] * SPEED_UNIT_MPS,
        reading_right_mps=wheels["right_units"] * SPEED_UNIT_MPS,
        frame_recv_s=frames["recv_s"][keep],
        frame_stamp_s=frames["stamp_s"][keep],
        frame_x_m=frames["x_m"][keep],
        frame_y_m=frames["y_m"][keep],
        frame_yaw_rad=frames["yaw_rad"][keep],
        digest=content_hash(folder),
    )


def lab_scenario(run: LabRun, overrides: Sequence[str] = ()) -> Scenario:
    """The scenario the run was made with (its ``scenario.toml``), with ``--overrides`` /
    ``--set`` items applied on top."""
    return validate(apply_overrides(run.raw_scenario, parse_overrides(list(overrides))),
                    source=str(run.path / SCENARIO_TOML))


HOLD_OUT_CONTEXT_S = 0.1
"""The held-out part of a run also keeps this much data before its cut [s], so its first
replay segment has a measured state to restart from: restarts begin 0.05 s before the cut
(``replay_sim.MAX_INTERPOLATION_GAP_S``) and compare samples from 0.05 s after a restart on
(``replay_sim.SAMPLE_MARGIN_S``), so every compared sample lies after the cut."""


def split_run(run: LabRun, held_out: float) -> tuple[LabRun, LabRun]:
    """(the part to fit, the part held out): the last ``held_out`` fraction (0 < f < 1) of the
    run's command time held out. The fit part ends at the cut; the held-out part's data
    start ``HOLD_OUT_CONTEXT_S`` earlier, for its first restart state only."""
    t0, t1 = float(run.command_send_s[0]), run.end_s
    cut = t0 + (1.0 - held_out) * (t1 - t0)

    def part(lo: float, hi: float, tag: str) -> LabRun:
        c = (run.command_send_s >= lo) & (run.command_send_s <= hi)
        r = (run.reading_s >= lo) & (run.reading_s <= hi)
        f = (run.frame_recv_s >= lo) & (run.frame_recv_s <= hi)
        return dataclasses.replace(
            run, path=run.path / tag,
            command_send_s=run.command_send_s[c], command_left_mps=run.command_left_mps[c],
            command_right_mps=run.command_right_mps[c], reading_s=run.reading_s[r],
            reading_rtt_s=run.reading_rtt_s[r], reading_send_s=run.reading_send_s[r],
            reading_left_mps=run.reading_left_mps[r], reading_right_mps=run.reading_right_mps[r],
            frame_recv_s=run.frame_recv_s[f], frame_stamp_s=run.frame_stamp_s[f],
            frame_x_m=run.frame_x_m[f], frame_y_m=run.frame_y_m[f],
            frame_yaw_rad=run.frame_yaw_rad[f])

    return (part(-math.inf, cut, f"[0, {1 - held_out:g}]"),
            part(cut - HOLD_OUT_CONTEXT_S, math.inf, f"[{1 - held_out:g}, 1]"))
