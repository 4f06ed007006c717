"""The twin's QTM server in virtual time, for tests: one ``VirtualClock`` loop holds the server,
a synthetic 100 Hz producer task and the test's clients (the stock ``qtm_rt`` or raw streams).

The producer publishes frames whose pose is a known function of the frame number (every 7th
frame occluded), so a client can check each frame it decodes. Time jumps whenever every task
waits: a client's ``await elapse(3.0)`` streams exactly 300 frames, at once.
"""

from __future__ import annotations

import asyncio
import math
import struct
from collections.abc import Awaitable, Callable
from typing import Any

from twin.clock import VirtualClock, elapse
from twin.qtm import protocol as qp
from twin.qtm.server import QtmServer, QtmServerConfig

RATE_HZ = 100.0
BODIES = ("khepera", "target")
OFF_GRID_S = 0.000_313_7
"""The clients start this far off the producer's 10 ms grid [s], so a client's sleep never ends
in the loop pass that sends a frame (the stock client would take a frame sent just before its
StreamFrames Stop as the reply to its next command)."""


def pose_of(n: int) -> tuple[float, float, float, float]:
    """The robot's published pose in frame n: (x_m, y_m, z_m, yaw_rad)."""
    return 0.001 * n, 0.5 * math.sin(0.01 * n), 0.03, math.remainder(0.02 * n, 2 * math.pi)


def occluded(n: int) -> bool:
    return n % 7 == 0


def frame_of(n: int) -> qp.QtmFrame:
    robot = qp.occluded_body() if occluded(n) else qp.pose_to_body6d(*pose_of(n))
    return qp.QtmFrame(n * 10_000, n, (robot, qp.pose_to_body6d(0.0, 0.0, 0.0, 0.0)))


async def produce(server: QtmServer, rate_hz: float = RATE_HZ) -> None:
    """Publish frame_of(n) at n / rate_hz on the server's clock, until cancelled."""
    start, n = server.clock.now(), 0
    while True:
        n += 1
        server.publish(frame_of(n))
        await server.clock.sleep_until(start + n / rate_hz)


def served(body: Callable[[QtmServer], Awaitable[Any]], *, producer: bool = True,
           clock: VirtualClock | None = None, **settings: Any) -> Any:
    """Run ``await body(server)`` against a fresh server (``settings`` for its config) with the
    producer (unless told not) on a virtual clock; returns what ``body`` returns."""
    clock = clock or VirtualClock()

    async def main() -> Any:
        server = QtmServer(QtmServerConfig(port=0, body_names=BODIES, frequency_hz=RATE_HZ,
                                           **settings), clock=clock)
        await server.start()
        task = asyncio.get_running_loop().create_task(produce(server)) if producer else None
        try:
            await elapse(OFF_GRID_S)
            return await body(server)
        finally:
            if task is not None:
                task.cancel()
            await server.close()

    return clock.run(main())


async def raw(server: QtmServer) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
    """A raw TCP client past the welcome packet."""
    reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
    assert await read_packet(reader) == (1, b"QTM RT Interface connected\0")
    return reader, writer


async def read_packet(reader: asyncio.StreamReader) -> tuple[int, bytes]:
    size, kind = struct.unpack("<II", await reader.readexactly(8))
    return kind, await reader.readexactly(size - 8)


async def closed(reader: asyncio.StreamReader) -> bool:
    """True once the server closed the connection (EOF or reset)."""
    try:
        return await reader.read(1) == b""
    except ConnectionResetError:
        return True
