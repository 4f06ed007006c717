"""A script's capture as the SDKs drive it: SetParameters before Start, the capture's end, Save,
GetCaptureC3D (read back with the ``c3d`` package), GetCaptureQTM, Close and its event.

A synthetic producer publishes 100 Hz frames (``tests.virtual_qtm.frame_of``) on the wall clock
to the stock client over a real socket; the C3D file is read back with the same library that
wrote it and compared with the TSV export of the same capture.
"""

from __future__ import annotations

import asyncio
import io
import math
import re
import socket
import struct
import subprocess
import sys
import threading
import time

import c3d
import numpy as np
import pytest
import qtm_rt

from tests.virtual_qtm import BODIES, RATE_HZ, frame_of
from twin.clock import elapse
from twin.qtm.markers import KHEPERA_CAP_MM
from twin.qtm.server import QtmServer, QtmServerConfig
from twin.standin.loop_thread import LoopThread

Event = qtm_rt.QRTEvent
JS_RT_VERSION = re.compile(r"^QTM Version is (\d+)\.(\d+)(?: (?:Beta)|(?:Alpha))? \(build (\d+)\)$")
SETTINGS = ("<QTM_Settings><General><Capture_Time>{t}</Capture_Time>"
            "<Start_On_External_Trigger>{trigger}</Start_On_External_Trigger>"
            "<External_Time_Base><Enabled>True</Enabled></External_Time_Base>"
            "</General></QTM_Settings>")


class Producer(threading.Thread):
    """Publish frame_of(n) at RATE_HZ on absolute wall-clock deadlines until halted."""

    def __init__(self, server: QtmServer) -> None:
        super().__init__(daemon=True)
        self.server = server
        self.halt = threading.Event()
        self.n = 0

    def run(self) -> None:
        start = time.monotonic()
        while not self.halt.is_set():
            self.n += 1
            self.server.publish(frame_of(self.n))
            self.halt.wait(max(0.0, start + self.n / RATE_HZ - time.monotonic()))


@pytest.fixture
def server(tmp_path):
    with LoopThread() as loop:
        qtm = QtmServer(QtmServerConfig(port=0, body_names=BODIES, frequency_hz=RATE_HZ,
                                        save_dir=tmp_path))
        loop.run(qtm.start())
        producer = Producer(qtm)
        producer.start()
        yield qtm
        producer.halt.set()
        producer.join()
        loop.run(qtm.close())


async def _refused(call) -> bytes:
    with pytest.raises(qtm_rt.QRTCommandException) as info:
        await call
    return info.value.value


def _packet(sock: socket.socket) -> tuple[int, bytes]:
    size, kind = struct.unpack("<II", _exact(sock, 8))
    return kind, _exact(sock, size - 8)


def _exact(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        assert chunk, "the server closed the connection"
        data += chunk
    return data


def _command(sock: socket.socket, text: str) -> list[tuple[int, bytes]]:
    """Send a command; the packets up to its reply (events skipped), C3D file included."""
    data = text.encode() + b"\0"
    sock.sendall(struct.pack("<II", 8 + len(data), 1) + data)
    packets = []
    while True:
        kind, body = _packet(sock)
        if kind == 6:
            continue
        packets.append((kind, body))
        if kind != 1 or body != b"Sending capture\0":
            return packets


def test_set_parameters_capture_time_trigger_and_refusals(server):
    async def session():
        connection = await qtm_rt.connect("127.0.0.1", server.port, version="1.25")
        seen = {"not_master": await _refused(connection.send_xml(SETTINGS.format(
            t="0.5", trigger="False")))}
        await connection.take_control("")
        seen["frequency"] = await _refused(connection.send_xml(
            "<QTM_Settings><General><Frequency>50</Frequency></General></QTM_Settings>"))
        seen["image"] = await _refused(connection.send_xml(
            "<QTM_Settings><Image><Camera><ID>1</ID></Camera></Image></QTM_Settings>"))
        seen["garbage"] = await _refused(connection.send_xml("<QTM_Settings><General>"))
        seen["negative"] = await _refused(connection.send_xml(SETTINGS.format(
            t="-1", trigger="False")))
        seen["ok"] = await connection.send_xml(SETTINGS.format(t="0.5", trigger="True"))
        seen["general"] = await connection.get_parameters(["general"])
        await connection.start()
        seen["waiting"] = await connection.await_event(Event.EventWaitingForTrigger, timeout=5)
        seen["busy"] = await _refused(connection.send_xml(SETTINGS.format(t="1", trigger="True")))
        await connection.trig()
        await connection.await_event(Event.EventCaptureStarted, timeout=5)
        seen["stopped"] = await connection.await_event(Event.EventCaptureStopped, timeout=5)
        seen["same_rate"] = await connection.send_xml(
            "<QTM_Settings><General><Frequency>100</Frequency>"
            "<Start_On_External_Trigger>False</Start_On_External_Trigger>"
            "<Start_On_Trigger_Software>False</Start_On_Trigger_Software>"
            "</General></QTM_Settings>")
        connection.disconnect()
        return seen

    seen = asyncio.run(session())
    assert seen["not_master"] == b"You must be master to change settings"
    for key in ("frequency", "image", "garbage", "negative", "busy"):
        assert seen[key] == b"Setting parameters failed", key
    assert seen["ok"] == seen["same_rate"] == b"Setting parameters succeeded"
    general = seen["general"].decode()
    assert "<Capture_Time>0.500</Capture_Time>" in general
    assert "<Start_On_External_Trigger>True</Start_On_External_Trigger>" in general
    assert "<External_Time_Base><Enabled>True</Enabled>" in general
    assert seen["waiting"] == Event.EventWaitingForTrigger
    assert seen["stopped"] == Event.EventCaptureStopped  # Capture_Time took effect
    assert len(server.last_capture.frames) == 50  # 0.5 s at 100 Hz
    assert server.measurement.wait_for_trigger is False


@pytest.mark.filterwarnings("ignore:No analog data found in file")
def test_capture_as_c3d_and_qtm_file_then_close_event(server, tmp_path):
    events: list = []

    async def session():
        connection = await qtm_rt.connect("127.0.0.1", server.port, version="1.25",
                                          on_event=events.append)
        await connection.take_control("")
        await connection.start()
        await connection.await_event(Event.EventCaptureStarted, timeout=5)
        await elapse(0.3)
        await connection.stop()
        await connection.await_event(Event.EventCaptureStopped, timeout=5)
        seen = {"saved": await connection.save("trial.qtm")}
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=5.0)
        _packet(sock)
        seen["c3d"] = _command(sock, "GetCaptureC3D")  # a second client, blocking: the SDK
        seen["qtm"] = _command(sock, "GetCaptureQTM")
        seen["close"] = await connection.close()
        await connection.await_event(Event.EventConnectionClosed, timeout=5)
        seen["after_close"] = _command(sock, "GetCaptureC3D")
        sock.close()
        connection.disconnect()
        return seen

    seen = asyncio.run(session())
    assert seen["saved"] == b"Measurement saved" and seen["close"] == b"Closing file"
    assert events[-1] == Event.EventConnectionClosed
    assert seen["after_close"] == [(0, b"No capture to get\0")]
    assert seen["c3d"][0] == (1, b"Sending capture\0") and seen["c3d"][1][0] == 5
    assert seen["qtm"] == [(0, b"Error sending QTM file\0")]
    reader = c3d.Reader(io.BytesIO(seen["c3d"][1][1]))
    labels = [label.strip() for label in reader.point_labels]
    assert labels == [f"khepera - {i}" for i in range(1, 5)] + [f"target - {i}" for i in (1, 2, 3)]
    assert reader.point_rate == RATE_HZ
    frames = [points for _, points, _ in reader.read_frames()]
    assert len(frames) == len(server.last_capture.frames) >= 20
    tsv = (tmp_path / "trial_6d.tsv").read_text().splitlines()
    rows = [line.split("\t") for line in tsv[tsv.index(next(
        x for x in tsv if x.startswith("Frame\t"))) + 1:]]
    for points, row in zip(frames, rows, strict=True):
        if row[2] == "NaN":  # a lost body: C3D's invalid residual
            assert np.all(points[:4, 3] == -1)
            continue
        position = np.array([float(v) for v in row[2:5]])
        rotation = np.array([float(v) for v in row[9:18]]).reshape(3, 3).T
        expected = position + rotation @ np.array(KHEPERA_CAP_MM[0])
        assert points[0, :3] == pytest.approx(expected, abs=0.01)
    assert math.isclose(np.linalg.norm(frames[0][4, :3]), 300.0, abs_tol=0.01)  # target post


def test_save_refuses_bad_names_with_an_error_packet_and_keeps_the_connection(server,
                                                                              tmp_path):
    async def session():
        connection = await qtm_rt.connect("127.0.0.1", server.port, version="1.25")
        await connection.take_control("")
        await connection.start()
        await connection.await_event(Event.EventCaptureStarted, timeout=5)
        await connection.stop()
        await connection.await_event(Event.EventCaptureStopped, timeout=5)
        refusals = [await _refused(connection.save(name)) for name in
                    ("x" * 300, "../escape", ".hidden_6d", "bell\x07", "C:\\data\\run")]
        saved = await connection.save("ok")
        version = await connection.qtm_version()
        connection.disconnect()
        return refusals, saved, version

    refusals, saved, version = asyncio.run(session())
    assert refusals[0] == b"Invalid file name: 300 characters, at most 200"
    assert all(r.startswith(b"Invalid file name") for r in refusals)
    assert saved == b"Measurement saved"
    assert JS_RT_VERSION.search(version.decode()) and b"twin" not in version  # QTM's form
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok_6d.tsv"]
    assert not (tmp_path.parent / "escape_6d.tsv").exists()


def test_serve_refuses_a_save_dir_that_is_a_file_before_binding(tmp_path):
    file = tmp_path / "notafolder"
    file.write_text("x")
    done = subprocess.run([sys.executable, "-c", "import sys; from twin.cli import main; "
                           "sys.exit(main())", "serve", "--save-dir", str(file), "--qtm-port", "0",
                           "--robot-port", "0", "--no-discovery"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--save-dir" in done.stderr and "is a file" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and file.read_text() == "x"
