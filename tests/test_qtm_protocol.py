"""QTM RT packets: the data packet the server sends read back by the stock client's own parser,
text packets, stream splitting, limits."""

from __future__ import annotations

import math
import struct

import pytest
from qtm_rt.packet import QRTPacket

from twin.errors import ProtocolError
from twin.lab.frames import body6d_to_pose
from twin.qtm import protocol as qp
from twin.qtm.components import encode_data


def _frame() -> qp.QtmFrame:
    return qp.QtmFrame(
        timestamp_us=1_234_567_890,
        frame_number=42,
        bodies=(qp.pose_to_body6d(0.5, -0.25, 0.03, 2.5), qp.occluded_body()),
        drop_rate=3,
        out_of_sync_rate=1,
    )


def test_pose_to_body6d_is_millimetres_and_column_major():
    body = qp.pose_to_body6d(1.0, 2.0, 0.5, math.pi / 2)
    assert body.position_mm == (1000.0, 2000.0, 500.0)
    # column-major Rz(90 deg): first column (cos, sin, 0) = (0, 1, 0)
    assert body.rotation[0] == pytest.approx(0.0, abs=1e-15)
    assert body.rotation[1] == pytest.approx(1.0)
    assert body.rotation[3] == pytest.approx(-1.0)
    assert not body.occluded


@pytest.mark.parametrize("yaw", [-3.0, -1.0, 0.0, 0.7, 3.1])
def test_body6d_to_pose_inverts_pose_to_body6d(yaw):
    body = qp.pose_to_body6d(0.123, -0.456, 0.01, yaw)
    x, y, z, back = body6d_to_pose(body.position_mm, body.rotation)
    assert (x, y, z) == pytest.approx((0.123, -0.456, 0.01))
    assert back == pytest.approx(yaw)


def test_occluded_body_is_all_nan():
    body = qp.occluded_body()
    assert body.occluded
    assert all(math.isnan(v) for v in (*body.position_mm, *body.rotation))


def test_the_6d_packet_the_server_sends_reads_back_in_the_stock_client():
    packet = encode_data(_frame())  # the server's encoder; by default the plain 6D component
    size, kind = qp.HEADER.unpack_from(packet)
    assert size == len(packet) == 8 + 16 + 8 + 8 + 2 * 48
    assert kind == qp.PacketType.DATA
    back = QRTPacket(packet[8:])
    assert (back.timestamp, back.framenumber) == (1_234_567_890, 42)
    header, bodies = back.get_6d()
    assert (header.body_count, header.drop_rate, header.out_of_sync_rate) == (2, 3, 1)
    position, rotation = bodies[0]
    assert (position.x, position.y, position.z) == pytest.approx((500.0, -250.0, 30.0))
    assert math.atan2(rotation.matrix[1], rotation.matrix[0]) == pytest.approx(2.5, abs=1e-6)
    assert math.isnan(bodies[1][0].x) and all(math.isnan(v) for v in bodies[1][1].matrix)


def test_a_component_that_needs_markers_is_refused_without_them():
    with pytest.raises(ValueError, match="component 6dres needs the frame's markers"):
        encode_data(_frame(), ("6d", "6dres"))


def test_text_packets_are_nul_terminated():
    packet = qp.encode_command(qp.WELCOME)
    assert packet[8:] == b"QTM RT Interface connected\0"
    assert qp.HEADER.unpack_from(packet) == (len(packet), 1)
    assert qp.HEADER.unpack_from(qp.encode_error("x"))[1] == 0
    assert qp.encode_no_more_data() == struct.pack("<II", 8, 4)


def test_decode_text_accepts_missing_nul_and_refuses_non_ascii():
    assert qp.decode_text(b"Version 1.25") == "Version 1.25"
    assert qp.decode_text(b"Version 1.25\0junk") == "Version 1.25"
    with pytest.raises(ProtocolError, match="ASCII"):
        qp.decode_text(b"\xff\xfe")


def test_reader_splits_a_stream_cut_anywhere():
    stream = qp.encode_command("Version 1.25") + encode_data(_frame()) + qp.encode_xml("<a/>")
    for cut in range(1, len(stream)):
        reader = qp.PacketReader()
        packets = reader.feed(stream[:cut]) + reader.feed(stream[cut:])
        assert [k for k, _ in packets] == [1, 3, 2]
        assert packets[0][1] == b"Version 1.25\0"


@pytest.mark.parametrize("size", [0, 7, qp.MAX_INCOMING_PACKET_BYTES + 1, 0xFFFFFFFF])
def test_reader_refuses_bad_sizes(size):
    with pytest.raises(ProtocolError, match=f"packet size {size}"):
        qp.PacketReader().feed(struct.pack("<II", size, 1))
