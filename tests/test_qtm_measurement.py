"""Measurement control, events, refusals and UDP of the twin's QTM server, via the stock client.

A synthetic producer publishes 100 Hz frames (tests.test_qtm_server); every refusal must be an
error packet on a connection that stays usable.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import struct
import time

import pytest
import qtm_rt
from qtm_rt.packet import QRTComponentType, QRTPacket

from tests.test_qtm_server import BODIES, RATE_HZ, Producer
from twin.qtm import protocol as qp
from twin.qtm.server import QtmServer, QtmServerConfig
from twin.standin.loop_thread import LoopThread

Event = qtm_rt.QRTEvent


@pytest.fixture
def served(tmp_path):
    def make(**settings) -> QtmServer:
        server = QtmServer(QtmServerConfig(port=0, body_names=BODIES, frequency_hz=RATE_HZ,
                                           save_dir=tmp_path, **settings))
        loop.run(server.start())
        producer = Producer(server)
        producer.start()
        started.append((server, producer))
        return server

    started: list[tuple[QtmServer, Producer]] = []
    with LoopThread() as loop:
        yield make
        for server, producer in started:
            producer.halt.set()
            producer.join()
            loop.run(server.close())


async def _refused(call) -> bytes:
    with pytest.raises(qtm_rt.QRTCommandException) as info:
        await call
    return info.value.value


def test_control_is_exclusive_and_ends_with_the_connection(served):
    server = served()

    async def two_clients():
        a = await qtm_rt.connect("127.0.0.1", server.port)
        b = await qtm_rt.connect("127.0.0.1", server.port)
        first = await a.take_control("password")
        again = await _refused(a.take_control("password"))  # qtm_rt expects "now master" only
        taken = await _refused(b.take_control("password"))
        not_master = await _refused(b.new())
        a.disconnect()
        second = None
        for _ in range(50):  # the server frees control once it sees a's connection close
            await asyncio.sleep(0.1)
            with contextlib.suppress(qtm_rt.QRTCommandException):
                second = await b.take_control("password")
                break
        b.disconnect()
        return first, again, taken, not_master, second

    first, again, taken, not_master, second = asyncio.run(two_clients())
    assert (first, second) == (b"You are now master", b"You are now master")
    assert "b'You are already master'" in again
    assert taken.endswith(b") is already master") and taken.startswith(b"127.0.0.1 (")
    assert not_master == b"You must be master to issue this command"


def test_password(served):
    server = served(password="secret")

    async def session():
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        wrong = await _refused(connection.take_control("guess"))
        right = await connection.take_control("secret")
        connection.disconnect()
        return wrong, right

    assert asyncio.run(session()) == (b"Wrong or missing password", b"You are now master")


def test_refusals_are_error_packets_and_the_connection_stays(served):
    server = served()

    async def session():
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        await connection.take_control("")
        refusals = [
            await _refused(connection.save("x")),
            await _refused(connection.set_qtm_event("label")),
            await _refused(connection.trig()),
            await _refused(connection.start(rtfromfile=True)),
            await _refused(connection.load("")),
            await _refused(connection.get_current_frame(components=["image"])),
            await _refused(connection.calibrate()),  # the SDK's calibration example
        ]
        await connection.start()
        refusals.append(await _refused(connection.start()))
        refusals.append(await _refused(connection.set_qtm_event("x" * 65)))
        refusals.append(await _refused(connection.close()))
        order = await connection.byte_order()
        connection.disconnect()
        return refusals, order

    refusals, order = asyncio.run(session())
    assert refusals[:5] == [b"No measurement to save", b"QTM is not capturing",
                            b"QTM not waiting for trig", b"No file open", b"Missing file name"]
    assert b"image is not available" in refusals[5]
    assert refusals[6] == b"Command not supported by the twin: calibrate"
    assert refusals[7:] == [b"Measurement is already running", b"Event label too long",
                            b"Measurement is running; Stop it first"]
    assert order == b"Byte order is little endian"


def test_events_reach_every_client_and_getstate_follows(served):
    server = served(capture_time_s=0.3)

    async def session():
        events: list = []
        master = await qtm_rt.connect("127.0.0.1", server.port)
        watcher = await qtm_rt.connect("127.0.0.1", server.port, on_event=events.append)
        await master.take_control("")
        await master.start()
        await watcher.await_event(Event.EventCaptureStarted, timeout=2)
        during = await watcher.get_state()
        await watcher.await_event(Event.EventCaptureStopped, timeout=3)  # capture time over
        after = await watcher.get_state()
        master.disconnect()
        watcher.disconnect()
        return events, during, after

    events, during, after = asyncio.run(session())
    assert during == Event.EventCaptureStarted and after == Event.EventCaptureStopped
    assert Event.EventCaptureStarted in events and Event.EventCaptureStopped in events
    capture = server.last_capture
    assert len(capture.frames) == 30  # 0.3 s at 100 Hz: the capture time
    numbers = [f[0] for f in capture.frames]
    assert numbers == list(range(numbers[0], numbers[0] + 30))


def test_close_stops_the_stream_and_new_restarts_the_clock(served):
    server = served()

    async def session():
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        await connection.take_control("")
        got: list = []
        await connection.stream_frames(components=["6d"], on_packet=got.append)
        await asyncio.sleep(0.3)
        closed = await connection.close()
        await connection.await_event(Event.EventConnectionClosed, timeout=2)
        n_closed = len(got)
        await asyncio.sleep(0.3)
        quiet = len(got) - n_closed
        state = await connection.get_state()
        await connection.new()
        await connection.await_event(Event.EventConnected, timeout=2)
        await asyncio.sleep(0.3)
        connection.disconnect()
        return closed, quiet, state, got[n_closed:]

    closed, quiet, state, after = asyncio.run(session())
    assert closed == b"Closing connection" and quiet == 0
    assert state == Event.EventConnectionClosed
    assert after[0].framenumber == 1 and after[0].timestamp == 0  # a new measurement


def test_shutting_down_event_on_close():
    events: list = []
    with LoopThread() as loop:
        server = QtmServer(QtmServerConfig(port=0, body_names=BODIES))
        loop.run(server.start())

        async def session():
            await qtm_rt.connect("127.0.0.1", server.port, on_event=events.append)
            await asyncio.to_thread(loop.run, server.close())
            await asyncio.sleep(1.0)

        asyncio.run(session())
    assert events == [Event.EventQTMShuttingDown]


def test_every_component_in_one_current_frame(served):
    server = served()
    names = ["3d", "3dres", "3dnolabels", "3dnolabelsres", "6d", "6dres", "6deuler", "6deulerres"]

    async def session():
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        packet = await connection.get_current_frame(components=names)
        connection.disconnect()
        return packet

    packet = asyncio.run(session())
    assert len(packet.components) == 8
    labelled = packet.get_3d_markers_residual()[1]
    assert len(labelled) == 7  # the cap (4) and the target's post (3)
    unlabelled = packet.get_3d_markers_no_label_residual()[1]
    assert [m.id for m in unlabelled] == [i + 1 for i, m in enumerate(labelled)
                                          if not math.isnan(m.x)]
    residuals = [b[2].residual for b in packet.get_6d_residual()[1]]
    assert all(0 < r < 2 for r in residuals if not math.isnan(r))


def _udp_receiver() -> socket.socket:
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(2.0)
    return receiver


@pytest.mark.parametrize("address", ["", "127.0.0.1:"])
def test_udp_streaming(served, address):
    server = served()
    receiver = _udp_receiver()
    port = receiver.getsockname()[1]
    with socket.create_connection(("127.0.0.1", server.port), timeout=2) as tcp:
        tcp.sendall(qp.encode_command("Version 1.25"))
        tcp.sendall(qp.encode_command(f"StreamFrames AllFrames UDP:{address}{port} 6D 3D"))
        packets = []
        for _ in range(30):
            data = receiver.recv(65536)
            size, kind = struct.unpack_from("<II", data)
            assert (size, kind) == (len(data), qp.PacketType.DATA)
            packets.append(QRTPacket(data[8:]))
        tcp.sendall(qp.encode_command("StreamFrames Stop"))
        time.sleep(0.1)
        receiver.settimeout(0.2)
        with pytest.raises(TimeoutError):
            while True:
                receiver.recv(65536)
    receiver.close()
    numbers = [p.framenumber for p in packets]
    assert numbers == list(range(numbers[0], numbers[0] + 30))
    assert set(packets[0].components) == {QRTComponentType.Component6d,
                                          QRTComponentType.Component3d}


def test_udp_port_out_of_range_is_refused(served):
    server = served()

    async def session():
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        text = await _refused(connection.stream_frames(frames="allframes udp:80",
                                                       components=["6d"], on_packet=print))
        connection.disconnect()
        return text

    assert asyncio.run(session()) == b"UDP streaming: port 80 outside 1023..65535"


def test_close_sends_no_more_data_then_the_event(served):
    from tests.test_qtm_server import _read_packet

    server = served()
    with socket.create_connection(("127.0.0.1", server.port), timeout=2) as sock:
        assert _read_packet(sock) == (1, b"QTM RT Interface connected\0")
        sock.sendall(qp.encode_command("TakeControl"))
        assert _read_packet(sock) == (1, b"You are now master\0")
        sock.sendall(qp.encode_command("StreamFrames AllFrames 6D"))
        assert _read_packet(sock)[0] == qp.PacketType.DATA
        sock.sendall(qp.encode_command("Close"))
        kinds = []
        while qp.PacketType.EVENT not in kinds:
            kind, payload = _read_packet(sock)
            kinds.append(kind)
        assert payload == bytes([2])  # Connection Closed
        tail = [k for k in kinds if k != qp.PacketType.DATA]
        assert tail == [qp.PacketType.COMMAND, qp.PacketType.NO_MORE_DATA, qp.PacketType.EVENT]
