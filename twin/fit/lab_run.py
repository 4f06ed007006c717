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


def _read_csv(path: Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise ScenarioFileError(str(path), "missing: not a lab run folder of `twin lab` (it "
                                "writes ticks.csv, wheels.csv and frames.csv)")
    try:
        with path.open(encoding="utf-8", newline="") as handle:
            reader = csv.DictReader(handle)
            missing = [c for c in columns if c not in (reader.fieldnames or ())]
            if missing:
                raise ScenarioFileError(str(path), f"no column(s) {', '.join(missing)}")
            rows = [[(math.nan if row[c] in ("", None) else float(row[c])) for c in columns]
                    for row in reader]
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise ScenarioFileError(str(path), f"unreadable: {error}") from None
    table = np.array(rows, dtype=np.float64).reshape(-1, len(columns))
    return {c: table[:, i] for i, c in enumerate(columns)}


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
                                             "valid"))
    if ticks["send_s"].size < MIN_TICKS:
        raise ScenarioFileError(str(folder / TICKS_CSV),
                                f"{ticks['send_s'].size} ticks: a replay needs >= {MIN_TICKS}")
    keep = (frames["valid"] == 1) & (frames["recv_s"] >= 0.0) & np.isfinite(frames["x_m"])
    order = np.argsort(wheels["send_s"], kind="stable")
    wheels = {k: v[order] for k, v in wheels.items()}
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
    )


def lab_scenario(run: LabRun, overrides: Sequence[str] = ()) -> Scenario:
    """The scenario the run was made with (its ``scenario.toml``), with ``--overrides`` /
    ``--set`` items applied on top."""
    return validate(apply_overrides(run.raw_scenario, parse_overrides(list(overrides))),
                    source=str(run.path / SCENARIO_TOML))
