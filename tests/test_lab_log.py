"""The lab run's replay log: ticks.csv, wheels.csv, frames.csv."""

from __future__ import annotations

import csv
import math

import pytest

from twin.lab.lab_log import LabLog, rotation_to_rpy
from twin.qtm import protocol as qp
from twin.robot.mocap import MocapFrame


def _rows(path):
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_rotation_to_rpy_inverts_a_yaw_and_a_tilt():
    yaw = 0.7
    body = qp.pose_to_body6d(1.0, 2.0, 0.058, yaw)
    assert rotation_to_rpy(body.rotation) == pytest.approx((0.0, 0.0, yaw))
    c, s = math.cos(0.2), math.sin(0.2)  # pitch 0.2 about y, column-major
    assert rotation_to_rpy((c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c))[1] == pytest.approx(0.2)


def test_rows_are_on_the_loop_clock_and_early_frames_go_negative(tmp_path):
    log = LabLog(tmp_path)
    identity = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    log.frame(1_000_000_000, 7, 70_000, (100.0, -200.0, 58.0), identity)  # before the start
    log.start(1_010_000_000)
    log.frame(1_020_000_000, 8, 80_000, (math.nan,) * 3, (math.nan,) * 9)
    used = MocapFrame(7, 70_000_000, 5_000_000, 0.1, -0.2, 0.0, True)
    log.tick(0, 0, None, 100_000, 885, 885)
    log.tick(1, 20_000_000, used, 20_100_000, 900, 870)
    log.reading(1.0102, 1.0111, 884, 886)
    log.close()
    frames = _rows(tmp_path / "frames.csv")
    assert [f["frame_number"] for f in frames] == ["7", "8"]
    assert float(frames[0]["recv_s"]) == pytest.approx(-0.01)
    assert float(frames[0]["x_m"]) == pytest.approx(0.1) and frames[0]["valid"] == "1"
    assert frames[1]["x_m"] == "" and frames[1]["valid"] == "0"
    ticks = _rows(tmp_path / "ticks.csv")
    assert ticks[0]["frame_number"] == "-1" and ticks[0]["frame_stamp_s"] == ""
    assert float(ticks[1]["frame_stamp_s"]) == pytest.approx(0.07)
    assert float(ticks[1]["send_s"]) == pytest.approx(0.0201)
    wheels = _rows(tmp_path / "wheels.csv")
    assert float(wheels[0]["send_s"]) == pytest.approx(0.0002)
    assert float(wheels[0]["recv_s"]) == pytest.approx(0.0011)
    assert wheels[0]["left_units"] == "884"
