"""Measurement control, events, refusals and UDP of the twin's QTM server, via the stock client,
in virtual time (``tests.virtual_qtm``: server, 100 Hz producer and clients on one loop).

Every refusal must be an error packet on a connection that stays usable.
"""

from __future__ import annotations

import asyncio
import math
import socket
import struct

import pytest
import qtm_rt
from qtm_rt.packet import QRTComponentType, QRTPacket

from tests.virtual_qtm import raw, read_packet
from tests.virtual_qtm import served as serve_virtual
from twin.clock import elapse
from twin.qtm import protocol as qp

Event = qtm_rt.QRTEvent


@pytest.fixture
def served(tmp_path):
    """``served(body, **settings)``: ``await body(server)`` in virtual time, saving to tmp."""

    def run(body, **settings):
        return serve_virtual(body, save_dir=tmp_path, **settings)

    return run


async def _refused(call) -> bytes:
    with pytest.raises(qtm_rt.QRTCommandException) as info:
        await call
    return info.value.value


def test_control_is_exclusive_and_ends_with_the_connection(served):
    async def two_clients(server):
        a = await qtm_rt.connect("127.0.0.1", server.port)
        b = await qtm_rt.connect("127.0.0.1", server.port)
        first = await a.take_control("password")
        again = await _refused(a.take_control("password"))  # qtm_rt expects "now master" only
        taken = await _refused(b.take_control("password"))
        not_master = await _refused(b.new())
        a.disconnect()
        await server.wait_client_count(1)  # the server frees control when a's connection ends
        second = await b.take_control("password")
        b.disconnect()
        return first, again, taken, not_master, second

    first, again, taken, not_master, second = served(two_clients)
    assert (first, second) == (b"You are now master", b"You are now master")
    assert "b'You are already master'" in again
    assert taken.endswith(b") is already master") and taken.startswith(b"127.0.0.1 (")
    assert not_master == b"You must be master to issue this command"


def test_password(served):
    async def session(server):
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        wrong = await _refused(connection.take_control("guess"))
        right = await connection.take_control("secret")
        connection.disconnect()
        return wrong, right

    assert served(session, password="secret") == (b"Wrong or missing password",
                                                  b"You are now master")


def test_refusals_are_error_packets_and_the_connection_stays(served):
    async def session(server):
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

    refusals, order = served(session)
    assert refusals[:5] == [b"No measurement to save", b"QTM is not capturing",
                            b"QTM not waiting for trig", b"No file open", b"Missing file name"]
    assert b"image is not available" in refusals[5]
    assert refusals[6] == b"Command not supported by the twin: calibrate"
    assert refusals[7:] == [b"Measurement is already running", b"Event label too long",
                            b"Measurement is running; Stop it first"]
    assert order == b"Byte order is little endian"


def test_events_reach_every_client_and_getstate_follows(served):
    async def session(server):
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
        return events, during, after, server.last_capture

    events, during, after, capture = served(session, capture_time_s=0.3)
    assert during == Event.EventCaptureStarted and after == Event.EventCaptureStopped
    assert Event.EventCaptureStarted in events and Event.EventCaptureStopped in events
    assert len(capture.frames) == 30  # 0.3 s at 100 Hz: the capture time
    numbers = [f[0] for f in capture.frames]
    assert numbers == list(range(numbers[0], numbers[0] + 30))


def test_close_stops_the_stream_and_new_restarts_the_clock(served):
    async def session(server):
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        await connection.take_control("")
        got: list = []
        await connection.stream_frames(components=["6d"], on_packet=got.append)
        await elapse(0.3)
        closed = await connection.close()
        await connection.await_event(Event.EventConnectionClosed, timeout=2)
        n_closed = len(got)
        await elapse(0.3)
        quiet = len(got) - n_closed
        state = await connection.get_state()
        await connection.new()
        await connection.await_event(Event.EventConnected, timeout=2)
        await elapse(0.3)
        connection.disconnect()
        return closed, quiet, state, got[n_closed:]

    closed, quiet, state, after = served(session)
    assert closed == b"Closing connection" and quiet == 0
    assert state == Event.EventConnectionClosed
    assert after[0].framenumber == 1 and after[0].timestamp == 0  # a new measurement


def test_shutting_down_event_on_close(served):
    events: list = []

    async def session(server):
        lost = asyncio.get_running_loop().create_future()
        await qtm_rt.connect("127.0.0.1", server.port, on_event=events.append,
                             on_disconnect=lost.set_result)
        await server.close()
        await lost  # the event comes before the connection ends

    served(session, producer=False)
    assert events == [Event.EventQTMShuttingDown]


def test_every_component_in_one_current_frame(served):
    names = ["3d", "3dres", "3dnolabels", "3dnolabelsres", "6d", "6dres", "6deuler", "6deulerres"]

    async def session(server):
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        packet = await connection.get_current_frame(components=names)
        connection.disconnect()
        return packet

    packet = served(session)
    assert len(packet.components) == 8
    labelled = packet.get_3d_markers_residual()[1]
    assert len(labelled) == 7  # the cap (4) and the target's post (3)
    unlabelled = packet.get_3d_markers_no_label_residual()[1]
    assert [m.id for m in unlabelled] == [i + 1 for i, m in enumerate(labelled)
                                          if not math.isnan(m.x)]
    residuals = [b[2].residual for b in packet.get_6d_residual()[1]]
    assert all(0 < r < 2 for r in residuals if not math.isnan(r))


class UdpReceiver(asyncio.DatagramProtocol):
    """A loopback UDP socket on the loop; ``packets`` is a queue of the datagrams."""

    def __init__(self) -> None:
        self.packets: asyncio.Queue[bytes] = asyncio.Queue()

    def datagram_received(self, data: bytes, addr) -> None:
        self.packets.put_nowait(data)

    @classmethod
    async def open(cls):
        transport, receiver = await asyncio.get_running_loop().create_datagram_endpoint(
            cls, local_addr=("127.0.0.1", 0))
        return transport, receiver, transport.get_extra_info("sockname")[1]


async def udp_stream(server, target: str, count: int = 30):
    """``StreamFrames AllFrames UDP:<target> 6D 3D`` on a raw client; the first ``count``
    frames, and how many more arrive in the 0.2 s after ``StreamFrames Stop``."""
    transport, receiver, port = await UdpReceiver.open()
    reader, writer = await raw(server)
    writer.write(qp.encode_command("Version 1.25"))
    assert await read_packet(reader) == (1, b"Version set to 1.25\0")
    writer.write(qp.encode_command(f"StreamFrames AllFrames UDP:{target}{port} 6D 3D"))
    packets = []
    for _ in range(count):
        data = await asyncio.wait_for(receiver.packets.get(), 2.0)
        size, kind = struct.unpack_from("<II", data)
        assert (size, kind) == (len(data), qp.PacketType.DATA)
        packets.append(QRTPacket(data[8:]))
    writer.write(qp.encode_command("StreamFrames Stop"))
    await elapse(0.05)
    while not receiver.packets.empty():  # in flight before the Stop
        receiver.packets.get_nowait()
    await elapse(0.2)
    after = receiver.packets.qsize()
    writer.close()
    transport.close()
    return packets, after


@pytest.mark.parametrize("address", ["", "127.0.0.1:", "localhost:"])
def test_udp_streaming(served, address):
    packets, after = served(lambda server: udp_stream(server, address))
    assert after == 0
    numbers = [p.framenumber for p in packets]
    assert numbers == list(range(numbers[0], numbers[0] + 30))
    assert set(packets[0].components) == {QRTComponentType.Component6d,
                                          QRTComponentType.Component3d}


def test_a_udp_target_name_is_resolved_once_not_per_frame(served, monkeypatch):
    """Issue 27, 5: ``UDP:localhost:port`` is looked up once, off the loop; the frames go to
    the address found."""
    calls = []
    real = socket.getaddrinfo

    def counting(host, *args, **kw):
        calls.append(host)
        return real(host, *args, **kw)

    monkeypatch.setattr(socket, "getaddrinfo", counting)
    packets, _ = served(lambda server: udp_stream(server, "localhost:", count=200))
    assert len(packets) == 200 and calls.count("localhost") == 1


def test_a_udp_target_name_that_does_not_resolve_gets_an_error(served):
    async def session(server):
        reader, writer = await raw(server)
        writer.write(qp.encode_command("StreamFrames AllFrames UDP:no-such-host.invalid:4545 6D"))
        replies = [await read_packet(reader) for _ in range(1)]
        writer.write(qp.encode_command("ByteOrder"))  # the connection stays usable
        replies.append(await read_packet(reader))
        writer.close()
        return replies, server.stats.frames_dropped

    (error, order), _ = served(session)
    assert error[0] == qp.PacketType.ERROR
    assert error[1].startswith(b"Cannot resolve UDP address 'no-such-host.invalid'")
    assert order == (1, b"Byte order is little endian\0")


def test_udp_port_out_of_range_is_refused(served):
    async def session(server):
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        text = await _refused(connection.stream_frames(frames="allframes udp:80",
                                                       components=["6d"], on_packet=print))
        connection.disconnect()
        return text

    assert served(session) == b"UDP streaming: port 80 outside 1023..65535"


def test_close_sends_no_more_data_then_the_event(served):
    async def session(server):
        reader, writer = await raw(server)
        writer.write(qp.encode_command("TakeControl"))
        assert await read_packet(reader) == (1, b"You are now master\0")
        writer.write(qp.encode_command("StreamFrames AllFrames 6D"))
        assert (await read_packet(reader))[0] == qp.PacketType.DATA
        writer.write(qp.encode_command("Close"))
        kinds = []
        while qp.PacketType.EVENT not in kinds:
            kind, payload = await read_packet(reader)
            kinds.append(kind)
        writer.close()
        return kinds, payload

    kinds, payload = served(session)
    assert payload == bytes([2])  # Connection Closed
    tail = [k for k in kinds if k != qp.PacketType.DATA]
    assert tail == [qp.PacketType.COMMAND, qp.PacketType.NO_MORE_DATA, qp.PacketType.EVENT]


@pytest.mark.parametrize(("name", "error"), [
    ("x" * 300, b"Invalid file name: 300 characters, at most 200"),
    (".hidden", b"Invalid file name '.hidden': it must not start with a dot"),
    ("bad\x01name", b"Invalid file name 'bad\\x01name': control characters are not allowed"),
])
def test_save_refuses_bad_names_with_an_error_packet(served, tmp_path, name, error):
    """Issue 27, 18: a 300-character name got no error packet (the connection dropped); hidden
    and control-character names were written. Each is refused; the connection stays."""

    async def session(server):
        reader, writer = await raw(server)

        async def ask(command: str) -> tuple[int, bytes]:
            writer.write(qp.encode_command(command))
            while True:  # the reply, past the events the commands cause
                kind, text = await read_packet(reader)
                if kind != qp.PacketType.EVENT:
                    return kind, text

        assert await ask("TakeControl") == (1, b"You are now master\0")
        await ask("Start")
        await elapse(0.3)
        assert await ask("Stop") == (1, b"Stopping measurement\0")
        kind, text = await ask(f"Save {name}")
        _, order = await ask("ByteOrder")
        writer.close()
        return kind, text, order

    kind, text, order = served(session)
    assert (kind, text) == (qp.PacketType.ERROR, error + b"\0")
    assert order == b"Byte order is little endian\0"
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_save_writes_only_into_the_save_folder(served, tmp_path):
    async def session(server):
        connection = await qtm_rt.connect("127.0.0.1", server.port)
        await connection.take_control("")
        await connection.start()
        await connection.await_event(Event.EventCaptureStarted, timeout=2)
        await elapse(0.3)
        await connection.stop()
        await connection.await_event(Event.EventCaptureStopped, timeout=2)
        with pytest.raises(qtm_rt.QRTCommandException) as refused:
            await connection.save("../../outside/run.qtm")
        saved = await connection.save("run.qtm")
        connection.disconnect()
        return refused.value.value, saved

    refused, saved = served(session)
    assert refused.startswith(b"Invalid file name '../../outside/run.qtm': a base name without")
    assert saved == b"Measurement saved"
    assert [p.name for p in tmp_path.iterdir()] == ["run_6d.tsv"]  # nothing outside it
