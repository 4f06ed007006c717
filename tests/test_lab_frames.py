"""FrameReceiver and body lookup, fed with real data packets parsed by the stock client."""

from __future__ import annotations

import asyncio
import math

import pytest
from qtm_rt.packet import QRTPacket

from twin.clock import VirtualClock
from twin.lab.frames import FrameReceiver, LabError, body_index
from twin.qtm import protocol as qp
from twin.qtm.components import encode_data


def packet(n: int, robot: qp.Body6D) -> QRTPacket:
    frame = qp.QtmFrame(n * 10_000, n, (qp.pose_to_body6d(0.0, 0.0, 0.0, 0.0), robot))
    return QRTPacket(encode_data(frame)[8:])


def test_body_index():
    xml = ("<QTM_Parameters_Ver_1.25><The_6D><Body><Name>a</Name></Body>"
           "<Body><Name> khepera </Name></Body></The_6D></QTM_Parameters_Ver_1.25>")
    assert body_index(xml, "khepera") == 1
    with pytest.raises(LabError, match="bodies: \\['a', 'khepera'\\]"):
        body_index(xml, "robot")


def test_receiver_keeps_the_newest_frame_of_its_body_in_metres():
    clock = VirtualClock()

    async def run():
        receiver = FrameReceiver(body_index=1, clock=clock)
        receiver.on_packet(packet(1, qp.pose_to_body6d(0.5, -0.2, 0.05, 1.0)))
        assert receiver.first_valid.is_set()
        assert receiver.for_controller() is None  # nothing before t0 reaches the controller
        receiver.t0_ns = clock.now_ns()
        clock.advance(0.25)
        receiver.on_packet(packet(2, qp.pose_to_body6d(0.6, -0.1, 0.05, 1.1)))
        frame = receiver.for_controller()
        assert frame.frame_number == 2 and frame.valid
        assert (frame.x_m, frame.y_m, frame.yaw_rad) == pytest.approx((0.6, -0.1, 1.1), abs=1e-6)
        assert frame.capture_ns == 20_000 * 1000
        assert frame.arrival_ns == 250_000_000  # on the runner's clock, since t0
        receiver.on_packet(packet(3, qp.occluded_body()))
        lost = receiver.for_controller()
        assert not lost.valid and math.isnan(lost.x_m)
        assert receiver.last_valid.frame_number == 2
        assert (receiver.received, receiver.lost) == (2, 1)

    clock.run(run())


def test_receiver_ignores_packets_without_its_body():
    async def run():
        receiver = FrameReceiver(body_index=5)
        receiver.on_packet(packet(1, qp.pose_to_body6d(0.5, -0.2, 0.05, 1.0)))
        assert receiver.newest is None

    asyncio.run(run())
