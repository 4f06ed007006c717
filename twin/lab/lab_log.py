"""The lab run's replay log: what the controller used, what it sent, what came back, every frame.

Three CSV files in the run folder, on the runner's clock (monotonic, seconds since the loop's
t0; frames before the start have negative times), written as the run goes (flushed every
``FLUSH_S``) so a run that fails half-way leaves them readable:

- ``ticks.csv``: per tick k, the tick time ``t_s``, the QTM frame the controller used
  (``frame_number``, QTM timestamp ``frame_stamp_s``, ``frame_arrival_s``; -1 / empty if
  none), the command's send time ``send_s`` and its wheel units;
- ``wheels.csv``: every ``E`` reading: when the ``E`` was sent and its reply received
  (``send_s``, ``recv_s``) and the wheel speeds [speed units];
- ``frames.csv``: every QTM frame received (not only those a tick used): ``recv_s``, frame
  number, QTM timestamp ``stamp_s`` [s], the body's 6D pose (position [m], roll/pitch/yaw [rad],
  Z-Y-X from QTM's rotation matrix), ``valid``;
- ``target_frames.csv``, only when the runner tracks the target's body (``lab.target_body``):
  every QTM frame's target position as the controller got it: ``recv_s``, frame number,
  ``stamp_s`` [s], ``x_m``, ``y_m`` [m] (empty when QTM lost the target), ``valid``.

``twin replay`` and ``twin calibrate`` (``twin.fit``) read them back.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, TextIO

from twin.clock import WALL, Clock
from twin.lab.robot_client import RobotClient, RobotStream
from twin.units import MM_PER_M, NS_PER_S

TICKS_CSV = "ticks.csv"
WHEELS_CSV = "wheels.csv"
FRAMES_CSV = "frames.csv"
TICK_COLUMNS = ("k", "t_s", "frame_number", "frame_stamp_s", "frame_arrival_s", "send_s",
                "left_units", "right_units")
WHEEL_COLUMNS = ("send_s", "recv_s", "left_units", "right_units")
FRAME_COLUMNS = ("recv_s", "frame_number", "stamp_s", "x_m", "y_m", "z_m", "roll_rad",
                 "pitch_rad", "yaw_rad", "valid")
TARGETS_CSV = "target_frames.csv"
TARGET_COLUMNS = ("recv_s", "frame_number", "stamp_s", "x_m", "y_m", "valid")
FLUSH_S = 0.5
"""Longest time a row waits in memory before it is on disk [s]."""


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.9g}"
    return str(value)


def rotation_to_rpy(matrix: tuple[float, ...]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad], Z-Y-X, from QTM's column-major 3x3 matrix m:
    R_ij = m[3 j + i]; yaw = atan2(R_10, R_00), pitch = asin(-R_20), roll = atan2(R_21, R_22)."""
    m = [float(v) for v in matrix]
    pitch = math.asin(max(-1.0, min(1.0, -m[2]))) if math.isfinite(m[2]) else math.nan
    return math.atan2(m[5], m[8]), pitch, math.atan2(m[1], m[0])


class LabLog:
    """The three replay files of one lab run; ``t0_ns`` (monotonic) is set when the loop
    starts. Rows that arrive before that (frames of the pre-flight) keep absolute times
    until then and are converted at the start."""

    def __init__(self, out_dir: Path) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        self.t0_ns: int | None = None
        self._out_dir = out_dir
        self._closed = False
        self._files: dict[str, TextIO] = {}
        for name, columns in ((TICKS_CSV, TICK_COLUMNS), (WHEELS_CSV, WHEEL_COLUMNS),
                              (FRAMES_CSV, FRAME_COLUMNS)):
            self._open(name, columns)
        self._early_frames: list[tuple[str, int, tuple[Any, ...]]] = []
        self._last_flush = time.monotonic()
        self.frames = 0

    def _open(self, name: str, columns: tuple[str, ...]) -> None:
        handle = (self._out_dir / name).open("w", encoding="utf-8", newline="\n")
        handle.write(",".join(columns) + "\n")
        handle.flush()
        self._files[name] = handle

    def _since_t0(self, monotonic_ns: int) -> float:
        return (monotonic_ns - (self.t0_ns or 0)) / NS_PER_S

    def _write(self, name: str, row: tuple[Any, ...]) -> None:
        handle = self._files.get(name)
        if handle is None:
            return
        handle.write(",".join(_cell(v) for v in row) + "\n")
        if time.monotonic() - self._last_flush > FLUSH_S:
            self.flush()

    def start(self, t0_ns: int) -> None:
        """The loop's t0 [monotonic ns]: earlier frames are written with negative times."""
        self.t0_ns = t0_ns
        for name, arrival_ns, rest in self._early_frames:
            self._write(name, (self._since_t0(arrival_ns), *rest))
        self._early_frames.clear()

    def _frame_row(self, name: str, arrival_ns: int, rest: tuple[Any, ...]) -> None:
        """A frame row now, or (before the start) kept until ``start`` gives its time."""
        if self.t0_ns is None:
            self._early_frames.append((name, arrival_ns, rest))
        else:
            self._write(name, (self._since_t0(arrival_ns), *rest))

    def frame(self, arrival_ns: int, frame_number: int, stamp_us: int,
              position_mm: tuple[float, ...], rotation: tuple[float, ...]) -> None:
        """A received QTM frame of the body (arrival on the monotonic clock [ns])."""
        x, y, z = (float(v) / MM_PER_M for v in position_mm)
        roll, pitch, yaw = rotation_to_rpy(rotation)
        valid = int(math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw))
        rest = (int(frame_number), int(stamp_us) / 1e6, x, y, z, roll, pitch, yaw, valid)
        self.frames += 1
        self._frame_row(FRAMES_CSV, arrival_ns, rest)

    def target_frame(self, arrival_ns: int, frame_number: int, stamp_us: int,
                     x_m: float, y_m: float) -> None:
        """The target's position [m] in a received QTM frame (NaN: lost); the first call
        creates ``target_frames.csv``."""
        if self._closed:
            return
        if TARGETS_CSV not in self._files:
            self._open(TARGETS_CSV, TARGET_COLUMNS)
        valid = int(math.isfinite(x_m) and math.isfinite(y_m))
        self._frame_row(TARGETS_CSV, arrival_ns,
                        (int(frame_number), int(stamp_us) / 1e6, float(x_m), float(y_m), valid))

    def tick(self, k: int, t_ns: int, frame: Any, send_ns: int, left: int, right: int) -> None:
        """Tick k at ``t_ns`` (since t0): the frame the controller used (a MocapFrame with
        ``arrival_ns`` since t0, or None) and the command sent at ``send_ns`` (since t0)."""
        if frame is None:
            used: tuple[Any, ...] = (-1, math.nan, math.nan)
        else:
            used = (frame.frame_number, frame.capture_ns / NS_PER_S, frame.arrival_ns / NS_PER_S)
        self._write(TICKS_CSV, (k, t_ns / NS_PER_S, *used, send_ns / NS_PER_S, left, right))

    def reading(self, send_s: float, recv_s: float, left: int, right: int) -> None:
        """An ``E`` reply: send and receive times on the monotonic clock [s]."""
        t0 = (self.t0_ns or 0) / NS_PER_S
        self._write(WHEELS_CSV, (send_s - t0, recv_s - t0, left, right))

    def flush(self) -> None:
        self._last_flush = time.monotonic()
        for handle in self._files.values():
            handle.flush()

    def close(self) -> None:
        if self.t0_ns is None and self._early_frames:
            self.start(self._early_frames[-1][1])  # never started: times relative to the last
        self._closed = True
        for handle in self._files.values():
            handle.close()
        self._files.clear()


class RecordingStream(RobotStream):
    """``RobotStream`` that also hands every ``E`` reply, with its send and receive times, to
    ``log.reading``."""

    def __init__(self, client: RobotClient, reply_timeout_s: float, log: LabLog,
                 clock: Clock = WALL) -> None:
        super().__init__(client, reply_timeout_s, clock)
        self._log = log

    def _on_reply(self, line: str) -> None:
        expect, sent = self._pending[0] if self._pending else ("?", math.nan)
        super()._on_reply(line)
        if expect == "e":
            self._log.reading(sent, self.clock.now(), *self.speeds)
