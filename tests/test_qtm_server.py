"""The twin's QTM RT server driven by Qualisys' stock ``qtm_rt`` client over real sockets, in
virtual time (``tests.virtual_qtm``: server, 100 Hz producer and clients on one loop).

The producer publishes frames whose pose is a known function of the frame number (and every 7th
frame occluded), so the client can check each frame it decodes. Rates and counts are exact.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import socket
import struct
import xml.etree.ElementTree as ET

import pytest
import qtm_rt

from tests.virtual_qtm import (
    BODIES,
    RATE_HZ,
    closed,
    frame_of,
    occluded,
    pose_of,
    produce,
    raw,
    read_packet,
    served,
)
from twin.clock import elapse
from twin.qtm import protocol as qp
from twin.qtm.server import QtmServer


async def _connect(server: QtmServer):
    connection = await qtm_rt.connect("127.0.0.1", server.port, timeout=5)
    assert connection is not None
    return connection


async def _stream(server: QtmServer, frames: str, seconds: float):
    """Stream for ``seconds``, stop, disconnect; return [(arrival_s, packet)]."""
    connection = await _connect(server)
    got: list[tuple[float, object]] = []
    reply = await connection.stream_frames(
        frames=frames, components=["6d"], on_packet=lambda p: got.append((server.clock.now(), p))
    )
    assert reply == b"Ok"
    await elapse(seconds)
    await connection.stream_frames_stop()
    connection.disconnect()
    return got


async def good_client_works(server: QtmServer) -> None:
    """A fresh stock client still connects and receives frames."""
    got = await _stream(server, "allframes", 0.3)
    assert len(got) >= 29


async def no_clients(server: QtmServer) -> None:
    """Until the server has dropped every client (it notices a close on its next read)."""
    await asyncio.wait_for(server.wait_client_count(0), 2.0)


def test_connect_parameters_stream_rate_positions_nan_and_stop():
    async def session(server):
        connection = await _connect(server)
        version = await connection.qtm_version()
        xml = ET.fromstring(await connection.get_parameters(["6d"]))
        got: list[tuple[float, object]] = []
        await connection.stream_frames(
            frames="allframes", components=["6d"],
            on_packet=lambda p: got.append((server.clock.now(), p)),
        )
        await elapse(3.0)
        await connection.stream_frames_stop()
        stopped_at = len(got)
        await elapse(0.3)
        after_stop = len(got) - stopped_at
        connection.disconnect()
        return version, xml, got, after_stop

    version, xml, got, after_stop = served(session)
    assert version.startswith(b"QTM Version is")
    assert [n.text for n in xml.findall("*/Body/Name")] == list(BODIES)

    times = [t for t, _ in got]
    assert len(times) in (300, 301)  # 3 s at 100 Hz, whichever side of the edges
    assert (len(times) - 1) / (times[-1] - times[0]) == pytest.approx(RATE_HZ, rel=1e-9)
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
    assert after_stop == 0  # Stop goes out before the next frame is published


def test_frequency_divisor_decimates():
    got = served(lambda server: _stream(server, "frequencydivisor:4", 1.0))
    numbers = [p.framenumber for _, p in got]
    assert len(numbers) == 25
    assert {b - a for a, b in itertools.pairwise(numbers)} == {4}


def test_frequency_decimates_to_the_requested_rate():
    got = served(lambda server: _stream(server, "frequency:30", 1.5))
    numbers = [p.framenumber for _, p in got]
    spacing = (numbers[-1] - numbers[0]) / (len(numbers) - 1)
    assert spacing == pytest.approx(RATE_HZ / 30, rel=0.05)
    assert {b - a for a, b in itertools.pairwise(numbers)} <= {3, 4}


def test_unsupported_component_and_commands_get_error_packets():
    async def session(server):
        connection = await _connect(server)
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
        await good_client_works(server)
        return errors, state, byte_order

    errors, state, byte_order = served(session)
    assert b"2d is not available" in errors[0] and b"6DEulerRes" in errors[0]
    assert errors[1].startswith(b"Parameters not available: calibration")
    assert errors[2] == b"You must be master to issue this command"
    assert state == qtm_rt.QRTEvent.EventConnected  # RT preview
    assert byte_order == b"Byte order is little endian"


def test_get_current_frame_returns_the_next_frame():
    async def session(server):
        connection = await _connect(server)
        before = server.frame_number
        packet = await connection.get_current_frame(components=["6d"])
        connection.disconnect()
        return before, packet

    before, packet = served(session)
    header, bodies = packet.get_6d()
    assert header.body_count == 2
    n = packet.framenumber
    assert n == before + 1
    if not occluded(n):
        assert bodies[0][0].x == pytest.approx(pose_of(n)[0] * 1000, abs=1e-3)


# -- bad clients, each followed by a good one ---------------------------------------------------
def test_garbage_bytes_get_an_error_and_a_closed_connection():
    async def session(server):
        reader, writer = await raw(server)
        writer.write(b"hello, this is not QTM\r\n" * 4)
        kind, text = await read_packet(reader)
        assert kind == 0 and b"packet size" in text
        assert await closed(reader)
        writer.close()
        assert server.stats.protocol_closes == 1
        await good_client_works(server)

    served(session)


def test_oversized_header_is_refused():
    async def session(server):
        reader, writer = await raw(server)
        writer.write(struct.pack("<II", 10_000_000, 1) + b"x" * 100)
        kind, text = await read_packet(reader)
        assert kind == 0 and b"10000000" in text
        assert await closed(reader)
        writer.close()
        await good_client_works(server)

    served(session)


def test_unknown_command_and_bad_packets_keep_the_connection():
    async def session(server):
        reader, writer = await raw(server)

        async def ask(packet: bytes) -> tuple[int, bytes]:
            writer.write(packet)
            return await read_packet(reader)

        assert await ask(qp.encode_command("FlyToTheMoon now")) == (0, b"Parse error\0")
        assert (await ask(qp.encode_packet(qp.PacketType.COMMAND, b"\xff\xfe\xfd")))[0] == 0
        assert (await ask(qp.encode_packet(qp.PacketType.DATA, b"\0" * 16)))[0] == 0
        assert (await ask(qp.encode_command("version 9.9")))[1].startswith(
            b"Version NOT supported")
        kind, text = await ask(qp.encode_command("GetCurrentFrame UDP:4545 6D"))
        assert kind == 0 and b"GetCurrentFrame takes components, not 'udp:4545'" in text
        assert await ask(qp.encode_command("VERSION 1.25")) == (1, b"Version set to 1.25\0")
        writer.close()
        await good_client_works(server)

    served(session)


def test_client_vanishing_mid_stream():
    async def session(server):
        for _ in range(3):
            reader, writer = await raw(server)
            writer.write(qp.encode_command("StreamFrames AllFrames 6D"))
            assert (await read_packet(reader))[0] == qp.PacketType.DATA
            sock = writer.get_extra_info("socket")
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            writer.transport.abort()  # RST, with frames still being sent to it
        await no_clients(server)
        await good_client_works(server)

    served(session)


def test_ten_clients_at_once_and_the_eleventh_is_refused():
    async def many(server):
        connections = [await _connect(server) for _ in range(10)]
        counts = [0] * 10
        for i, connection in enumerate(connections):
            def count(_packet, i=i):
                counts[i] += 1
            await connection.stream_frames(components=["6d"], on_packet=count)
        extra = await qtm_rt.connect("127.0.0.1", server.port, timeout=2)
        await elapse(0.5)
        for connection in connections:
            await connection.stream_frames_stop()
            connection.disconnect()
        await no_clients(server)
        await good_client_works(server)
        return counts, extra

    counts, extra = served(many)
    assert extra is None
    assert min(counts) >= 49


def test_idle_connections_are_closed_and_free_their_slots():
    """Slowloris (issue 27, 18): ten connections that never send a whole packet hold every
    slot only until the idle timeout; a streaming client, silent as long, is kept."""

    async def session(server):
        streaming = await _connect(server)
        got: list = []
        await streaming.stream_frames(components=["6d"], on_packet=got.append)
        idle = [await raw(server) for _ in range(9)]
        idle[0][1].write(qp.encode_command("Version 1.25")[:5])  # a packet begun, never ended
        refused = await qtm_rt.connect("127.0.0.1", server.port, timeout=2)
        start = server.clock.now()
        for reader, _ in idle:
            assert await closed(reader)
        closed_after_s = server.clock.now() - start
        served_again = await _connect(server)  # a slot is free again
        before = len(got)
        await elapse(1.0)
        assert len(got) - before in (99, 100)  # the silent streaming client gets every frame
        served_again.disconnect()
        streaming.disconnect()
        return refused, closed_after_s, server.stats.idle_closes

    refused, closed_after_s, idle_closes = served(session, idle_timeout_s=5.0)
    assert refused is None  # all ten slots held
    assert closed_after_s == pytest.approx(5.0, abs=0.01) and idle_closes == 9


def test_a_client_that_does_not_read_loses_frames_not_the_server():
    async def session(server):
        lazy = socket.socket()
        lazy.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        lazy.setblocking(False)
        await asyncio.get_running_loop().sock_connect(lazy, ("127.0.0.1", server.port))
        lazy.send(qp.encode_command("StreamFrames AllFrames 6D"))
        await elapse(0.2)
        for n in range(1, 60_001):  # ~8 MB: more than any kernel socket buffer holds
            server.publish(frame_of(n))
        await elapse(0.5)
        assert server.stats.frames_dropped > 0
        producer = asyncio.get_running_loop().create_task(produce(server))
        try:
            await good_client_works(server)
        finally:
            producer.cancel()
            lazy.close()

    served(session, producer=False, max_buffered_bytes=2048)


def test_stream_before_the_first_frame_gets_no_more_data_then_frames():
    async def early(server):
        connection = await _connect(server)
        got = []
        reply = await connection.stream_frames(components=["6d"], on_packet=got.append)
        for n in range(1, 6):
            server.publish(frame_of(n))
        await elapse(0.3)
        connection.disconnect()
        return reply, got

    reply, got = served(early, producer=False)
    assert reply == b"Ok"
    assert [p.framenumber for p in got] == [1, 2, 3, 4, 5]


def test_publish_refuses_a_frame_with_the_wrong_body_count():
    from twin.qtm.server import QtmServerConfig

    server = QtmServer(QtmServerConfig(port=0, body_names=BODIES))
    with pytest.raises(qp.ProtocolError, match="1 bodies"):
        server.publish(qp.QtmFrame(0, 1, (qp.occluded_body(),)))
