"""The twin's QTM RT server driven by Qualisys' stock ``qtm_rt`` client over real sockets.

A synthetic producer thread publishes 100 Hz frames whose pose is a known function of the frame
number (and every 7th frame occluded), so the client can check each frame it decodes.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import socket
import struct
import threading
import time
import xml.etree.ElementTree as ET

import pytest
import qtm_rt

from twin.qtm import protocol as qp
from twin.qtm.server import QtmServer, QtmServerConfig
from twin.standin.loop_thread import LoopThread

RATE_HZ = 100.0
BODIES = ("khepera", "target")


def pose_of(n: int) -> tuple[float, float, float, float]:
    """The robot's published pose in frame n: (x_m, y_m, z_m, yaw_rad)."""
    return 0.001 * n, 0.5 * math.sin(0.01 * n), 0.03, math.remainder(0.02 * n, 2 * math.pi)


def occluded(n: int) -> bool:
    return n % 7 == 0


def frame_of(n: int) -> qp.QtmFrame:
    robot = qp.occluded_body() if occluded(n) else qp.pose_to_body6d(*pose_of(n))
    return qp.QtmFrame(n * 10_000, n, (robot, qp.pose_to_body6d(0.0, 0.0, 0.0, 0.0)))


class Producer(threading.Thread):
    """Publish frame_of(n) at RATE_HZ on absolute deadlines until stopped."""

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
            delay = start + self.n / RATE_HZ - time.monotonic()
            if delay > 0:
                time.sleep(delay)


@pytest.fixture(scope="module")
def served():
    with LoopThread() as loop:
        server = QtmServer(QtmServerConfig(port=0, body_names=BODIES, frequency_hz=RATE_HZ))
        loop.run(server.start())
        producer = Producer(server)
        producer.start()
        yield server
        producer.halt.set()
        producer.join()
        loop.run(server.close())


async def _connect(server: QtmServer):
    connection = await qtm_rt.connect("127.0.0.1", server.port, timeout=5)
    assert connection is not None
    return connection


async def _stream(server: QtmServer, frames: str, seconds: float):
    """Stream for ``seconds``, stop, disconnect; return [(arrival_s, packet)]."""
    connection = await _connect(server)
    got: list[tuple[float, object]] = []
    reply = await connection.stream_frames(
        frames=frames, components=["6d"], on_packet=lambda p: got.append((time.monotonic(), p))
    )
    assert reply == b"Ok"
    await asyncio.sleep(seconds)
    await connection.stream_frames_stop()
    connection.disconnect()
    return got


def good_client_works(server: QtmServer) -> None:
    """A fresh stock client still connects and receives frames."""
    got = asyncio.run(_stream(server, "allframes", 0.3))
    assert len(got) >= 10


def wait_for_no_clients(server: QtmServer, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while server.client_count and time.monotonic() < deadline:
        time.sleep(0.01)
    assert server.client_count == 0


def test_connect_parameters_stream_rate_positions_nan_and_stop(served):
    async def session():
        connection = await _connect(served)
        version = await connection.qtm_version()
        xml = ET.fromstring(await connection.get_parameters(["6d"]))
        got: list[tuple[float, object]] = []
        await connection.stream_frames(
            frames="allframes", components=["6d"],
            on_packet=lambda p: got.append((time.monotonic(), p)),
        )
        await asyncio.sleep(3.0)
        await connection.stream_frames_stop()
        stopped_at = len(got)
        await asyncio.sleep(0.3)
        after_stop = len(got) - stopped_at
        connection.disconnect()
        return version, xml, got, after_stop

    version, xml, got, after_stop = asyncio.run(session())
    assert version.startswith(b"QTM Version is")
    assert [n.text for n in xml.findall("*/Body/Name")] == list(BODIES)

    times = [t for t, _ in got]
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert rate == pytest.approx(RATE_HZ, rel=0.05)
    numbers = [p.framenumber for _, p in got]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))  # none lost

    seen_nan = 0
    for _, packet in got:
        header, bodies = packet.get_6d()
        assert header.body_count == 2
        (position, rotation) = bodies[0]
        n = packet.framenumber
        assert packet.timestamp == (n - 1) * 10_000  # the server's capture clock
        if occluded(n):
            seen_nan += 1
            assert math.isnan(position.x) and math.isnan(rotation.matrix[0])
            continue
        x, y, z, yaw = pose_of(n)
        assert (position.x, position.y, position.z) == pytest.approx(
            (x * 1000, y * 1000, z * 1000), abs=1e-3)
        assert math.atan2(rotation.matrix[1], rotation.matrix[0]) == pytest.approx(yaw, abs=1e-6)
    assert seen_nan >= len(got) // 7 - 1
    assert after_stop <= 1  # at most one frame already in flight when Stop was sent


def test_frequency_divisor_decimates(served):
    got = asyncio.run(_stream(served, "frequencydivisor:4", 1.0))
    numbers = [p.framenumber for _, p in got]
    assert len(numbers) >= 20
    assert {b - a for a, b in itertools.pairwise(numbers)} == {4}


def test_frequency_decimates_to_the_requested_rate(served):
    got = asyncio.run(_stream(served, "frequency:30", 1.5))
    numbers = [p.framenumber for _, p in got]
    spacing = (numbers[-1] - numbers[0]) / (len(numbers) - 1)
    assert spacing == pytest.approx(RATE_HZ / 30, rel=0.05)
    assert {b - a for a, b in itertools.pairwise(numbers)} <= {3, 4}


def test_unsupported_component_and_commands_get_error_packets(served):
    async def session():
        connection = await _connect(served)
        errors = []
        for call in (
            lambda: connection.stream_frames(components=["2d"], on_packet=print),
            lambda: connection.get_parameters(["calibration"]),
            lambda: connection.new(),
        ):
            with pytest.raises(qtm_rt.QRTCommandException) as info:
                await call()
            errors.append(info.value.value)
        state = await connection.get_state()
        byte_order = await connection.byte_order()
        connection.disconnect()
        return errors, state, byte_order

    errors, state, byte_order = asyncio.run(session())
    assert b"2d is not available" in errors[0] and b"6DEulerRes" in errors[0]
    assert errors[1].startswith(b"Parameters not available: calibration")
    assert errors[2] == b"You must be master to issue this command"
    assert state == qtm_rt.QRTEvent.EventConnected  # RT preview
    assert byte_order == b"Byte order is little endian"
    good_client_works(served)


def test_get_current_frame_returns_the_next_frame(served):
    async def session():
        connection = await _connect(served)
        packet = await connection.get_current_frame(components=["6d"])
        connection.disconnect()
        return packet

    packet = asyncio.run(session())
    header, bodies = packet.get_6d()
    assert header.body_count == 2
    n = packet.framenumber
    if not occluded(n):
        assert bodies[0][0].x == pytest.approx(pose_of(n)[0] * 1000, abs=1e-3)


# -- bad clients, each followed by a good one ---------------------------------------------------
def _raw(server: QtmServer) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=2.0)
    welcome = _read_packet(sock)
    assert welcome == (1, b"QTM RT Interface connected\0")
    return sock


def _read_exact(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionError("closed")
        data += chunk
    return data


def _read_packet(sock: socket.socket) -> tuple[int, bytes]:
    size, kind = struct.unpack("<II", _read_exact(sock, 8))
    return kind, _read_exact(sock, size - 8)


def _closed(sock: socket.socket) -> bool:
    try:
        return sock.recv(1) == b""
    except ConnectionResetError:
        return True


def test_garbage_bytes_get_an_error_and_a_closed_connection(served):
    before = served.stats.protocol_closes
    with _raw(served) as sock:
        sock.sendall(b"hello, this is not QTM\r\n" * 4)
        kind, text = _read_packet(sock)
        assert kind == 0 and b"packet size" in text
        assert _closed(sock)
    assert served.stats.protocol_closes == before + 1
    good_client_works(served)


def test_oversized_header_is_refused(served):
    with _raw(served) as sock:
        sock.sendall(struct.pack("<II", 10_000_000, 1) + b"x" * 100)
        kind, text = _read_packet(sock)
        assert kind == 0 and b"10000000" in text
        assert _closed(sock)
    good_client_works(served)


def test_unknown_command_and_bad_packets_keep_the_connection(served):
    with _raw(served) as sock:
        sock.sendall(qp.encode_command("FlyToTheMoon now"))
        assert _read_packet(sock) == (0, b"Parse error\0")
        sock.sendall(qp.encode_packet(qp.PacketType.COMMAND, b"\xff\xfe\xfd"))
        assert _read_packet(sock)[0] == 0
        sock.sendall(qp.encode_packet(qp.PacketType.DATA, b"\0" * 16))
        assert _read_packet(sock)[0] == 0
        sock.sendall(qp.encode_command("version 9.9"))
        assert _read_packet(sock)[1].startswith(b"Version NOT supported")
        sock.sendall(qp.encode_command("GetCurrentFrame UDP:4545 6D"))
        kind, text = _read_packet(sock)
        assert kind == 0 and b"GetCurrentFrame takes components, not 'udp:4545'" in text
        sock.sendall(qp.encode_command("VERSION 1.25"))
        assert _read_packet(sock) == (1, b"Version set to 1.25\0")
    good_client_works(served)


def test_client_vanishing_mid_stream(served):
    for _ in range(3):
        sock = _raw(served)
        sock.sendall(qp.encode_command("StreamFrames AllFrames 6D"))
        assert _read_packet(sock)[0] == qp.PacketType.DATA
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        sock.close()  # RST, with frames still being sent to it
    time.sleep(0.2)
    good_client_works(served)


def test_ten_clients_at_once_and_the_eleventh_is_refused(served):
    wait_for_no_clients(served)
    async def many():
        connections = [await _connect(served) for _ in range(10)]
        counts = [0] * 10
        for i, connection in enumerate(connections):
            def count(_packet, i=i):
                counts[i] += 1
            await connection.stream_frames(components=["6d"], on_packet=count)
        extra = await qtm_rt.connect("127.0.0.1", served.port, timeout=2)
        await asyncio.sleep(0.5)
        for connection in connections:
            await connection.stream_frames_stop()
            connection.disconnect()
        return counts, extra

    counts, extra = asyncio.run(many())
    assert extra is None
    assert min(counts) >= 30
    wait_for_no_clients(served)
    good_client_works(served)


def test_a_client_that_does_not_read_loses_frames_not_the_server():
    with LoopThread() as loop:
        server = QtmServer(QtmServerConfig(port=0, body_names=BODIES, frequency_hz=RATE_HZ,
                                           max_buffered_bytes=2048))
        loop.run(server.start())
        lazy = socket.socket()
        lazy.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        lazy.connect(("127.0.0.1", server.port))
        lazy.sendall(qp.encode_command("StreamFrames AllFrames 6D"))
        time.sleep(0.2)
        for n in range(1, 60_001):  # ~8 MB: more than any kernel socket buffer holds
            server.publish(frame_of(n))
        time.sleep(0.5)
        assert server.stats.frames_dropped > 0
        producer = Producer(server)
        producer.start()
        try:
            good_client_works(server)
        finally:
            producer.halt.set()
            producer.join()
            lazy.close()
            loop.run(server.close())


def test_stream_before_the_first_frame_gets_no_more_data_then_frames():
    with LoopThread() as loop:
        server = QtmServer(QtmServerConfig(port=0, body_names=BODIES, frequency_hz=RATE_HZ))
        loop.run(server.start())

        async def early():
            connection = await _connect(server)
            got = []
            reply = await connection.stream_frames(components=["6d"], on_packet=got.append)
            for n in range(1, 6):
                server.publish(frame_of(n))
            await asyncio.sleep(0.3)
            connection.disconnect()
            return reply, got

        reply, got = asyncio.run(early())
        loop.run(server.close())
    assert reply == b"Ok"
    assert [p.framenumber for p in got] == [1, 2, 3, 4, 5]


def test_publish_refuses_a_frame_with_the_wrong_body_count():
    server = QtmServer(QtmServerConfig(port=0, body_names=BODIES))
    with pytest.raises(qp.ProtocolError, match="1 bodies"):
        server.publish(qp.QtmFrame(0, 1, (qp.occluded_body(),)))
