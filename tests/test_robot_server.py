"""Robot endpoint and client over real loopback sockets: commands, safety stops, bad clients."""

from __future__ import annotations

import asyncio
import socket

import pytest

from twin.lab import robot_protocol as rp
from twin.lab.loop_thread import LoopThread
from twin.lab.robot_client import RobotClient, send_stop_blocking
from twin.lab.robot_server import RobotServer, RobotServerConfig


class Wheels:
    """A stand-in wheel pair that records every set-point."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, int]] = []
        self.speeds = (0, 0)

    def set(self, left: int, right: int) -> None:
        self.calls.append((left, right))
        self.speeds = (left, right)

    def read(self) -> tuple[int, int]:
        return self.speeds


async def _server(timeout_ms: int = 60_000, **kw) -> tuple[RobotServer, Wheels]:
    wheels = Wheels()
    server = RobotServer(wheels.set, wheels.read,
                         RobotServerConfig(port=0, timeout_ms=timeout_ms, **kw))
    await server.start()
    return server, wheels


async def _raw(server: RobotServer, payload: bytes) -> bytes:
    """Send raw bytes, return everything the server sends until it closes or goes quiet."""
    reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
    writer.write(payload)
    data = b""
    try:
        while chunk := await asyncio.wait_for(reader.read(4096), 0.3):
            data += chunk
    except (asyncio.TimeoutError, ConnectionError):
        pass
    writer.close()
    return data


async def _still_works(server: RobotServer) -> None:
    client = await RobotClient.connect("127.0.0.1", server.port)
    assert await client.version() == (rp.PROTOCOL_VERSION, "khepera-twin")
    await client.close()


def test_commands_and_replies():
    async def session():
        server, wheels = await _server()
        client = await RobotClient.connect("127.0.0.1", server.port)
        await client.set_speeds(300, -150)
        assert wheels.speeds == (300, -150)
        assert await client.read_speeds() == (300, -150)
        await client.stop()
        assert wheels.speeds == (0, 0)
        await client.set_command_timeout(0.25)
        assert server.timeout_ms == 250
        with pytest.raises(rp.RobotProtocolError) as info:
            await client.set_speeds(1300, 0)
        assert info.value.code == "range"
        assert wheels.speeds == (0, 0)  # refused command changed nothing
        assert await client.version() == (1, "khepera-twin")
        await client.close()
        await server.close()

    asyncio.run(session())


def test_bad_lines_get_error_replies_and_the_connection_stays():
    async def session():
        server, wheels = await _server()
        reply = await _raw(server, b"FLY\nD,5000,0\n\xff\xfe\n\nD,10,20\r\nE\n")
        await _still_works(server)
        await server.close()
        return reply, wheels

    reply, wheels = asyncio.run(session())
    lines = reply.decode().splitlines()
    assert lines[0].startswith("!,unknown,")
    assert lines[1].startswith("!,range,")
    assert lines[2].startswith("!,syntax,")
    assert lines[3:] == ["d", "e,10,20"]
    assert (10, 20) in wheels.calls


def test_overlong_line_closes_that_connection_only():
    async def session():
        server, _ = await _server()
        reply = await _raw(server, b"D" * 10_000)
        await _still_works(server)
        assert server.errors >= 1
        await server.close()
        return reply

    assert asyncio.run(session()).startswith(b"!,toolong,")


def test_command_timeout_stops_the_wheels():
    async def session():
        server, wheels = await _server(timeout_ms=100)
        client = await RobotClient.connect("127.0.0.1", server.port)
        for _ in range(5):  # commands faster than the timeout keep it moving
            await client.set_speeds(200, 200)
            await asyncio.sleep(0.03)
        assert wheels.speeds == (200, 200) and server.timeouts == 0
        await asyncio.sleep(0.3)
        assert wheels.speeds == (0, 0) and server.timeouts == 1
        await client.close()
        await server.close()

    asyncio.run(session())


def test_commanding_client_vanishing_stops_the_wheels_others_do_not():
    async def session():
        server, wheels = await _server()
        driver = await RobotClient.connect("127.0.0.1", server.port)
        watcher = await RobotClient.connect("127.0.0.1", server.port)
        await driver.set_speeds(400, 400)
        await watcher.read_speeds()
        await watcher.close()
        await asyncio.sleep(0.1)
        assert wheels.speeds == (400, 400)
        sock = driver._writer.get_extra_info("socket")
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\1\0\0\0\0\0\0\0")
        driver._writer.transport.abort()  # vanish without a goodbye
        await asyncio.sleep(0.1)
        assert wheels.speeds == (0, 0)
        await _still_works(server)
        await server.close()

    asyncio.run(session())


def test_ten_clients_and_the_eleventh_is_busy():
    async def session():
        server, _ = await _server()
        clients = [await RobotClient.connect("127.0.0.1", server.port) for _ in range(10)]
        await asyncio.gather(*(c.read_speeds() for c in clients))
        extra = await RobotClient.connect("127.0.0.1", server.port)
        with pytest.raises(rp.RobotProtocolError) as info:
            await extra.read_speeds()
        assert info.value.code == "busy"
        for c in clients:
            await c.close()
        await extra.close()
        await asyncio.sleep(0.1)
        await _still_works(server)
        await server.close()

    asyncio.run(session())


def test_blocking_stop_from_another_thread():
    with LoopThread() as loop:
        server, wheels = loop.run(_server())

        async def drive():
            client = await RobotClient.connect("127.0.0.1", server.port)
            await client.set_speeds(100, 100)
            return client

        client = loop.run(drive())
        assert wheels.speeds == (100, 100)
        assert send_stop_blocking("127.0.0.1", server.port)
        assert wheels.speeds == (0, 0)
        loop.run(client.close())
        loop.run(server.close())
    assert not send_stop_blocking("127.0.0.1", server.port, timeout_s=0.2)
