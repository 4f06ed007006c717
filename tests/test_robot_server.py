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


def test_only_the_commanding_client_sets_the_timeout_in_force():
    """Issue 17 case 4: A sends T,300 and D and goes silent; B sends T,0 and leaves: the wheels
    stop 300 ms after A's last D all the same."""
    async def session():
        server, wheels = await _server(timeout_ms=1000)
        a = await RobotClient.connect("127.0.0.1", server.port)
        b = await RobotClient.connect("127.0.0.1", server.port)
        await a.set_command_timeout(0.3)
        await a.set_speeds(300, 300)
        start = asyncio.get_running_loop().time()
        await b.set_command_timeout(0.0)  # B's own; A commands, so A's 300 ms stays in force
        assert server.timeout_ms == 300
        await b.close()
        while wheels.speeds != (0, 0) and asyncio.get_running_loop().time() - start < 2.0:
            await asyncio.sleep(0.01)
        stopped_after = asyncio.get_running_loop().time() - start
        assert wheels.speeds == (0, 0) and server.timeouts == 1
        assert 0.25 < stopped_after < 0.6
        await a.close()
        await server.close()

    asyncio.run(session())


def test_a_client_timeout_applies_to_its_own_commands():
    async def session():
        server, wheels = await _server(timeout_ms=100)
        b = await RobotClient.connect("127.0.0.1", server.port)
        await b.set_command_timeout(0.5)
        await b.set_speeds(200, 200)
        await asyncio.sleep(0.25)  # past the server's 100 ms, within B's own 500 ms
        assert wheels.speeds == (200, 200) and server.timeouts == 0
        await asyncio.sleep(0.4)
        assert wheels.speeds == (0, 0) and server.timeouts == 1
        await b.close()
        await server.close()

    asyncio.run(session())


@pytest.mark.parametrize("timeout_ms", [0, -5, 60_001, True])
def test_the_server_timeout_must_be_positive(timeout_ms):
    from twin.errors import ScenarioError

    with pytest.raises(ScenarioError) as info:
        RobotServerConfig(port=0, timeout_ms=timeout_ms)
    assert info.value.key == "--robot-timeout-ms"


def test_a_client_that_pipelines_and_leaves_costs_a_few_log_lines(caplog):
    """Issue 17 case 11: 200 000 pipelined E, then a reset: no line per unsent reply."""
    import threading

    def flood(port: int) -> None:
        with socket.create_connection(("127.0.0.1", port)) as sock:
            sock.sendall(b"E\n" * 200_000)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\1\0\0\0\0\0\0\0")

    async def session():
        server, _ = await _server()
        thread = threading.Thread(target=flood, args=(server.port,))
        thread.start()
        while thread.is_alive():
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.5)
        await _still_works(server)
        await server.close()

    with caplog.at_level("INFO"):
        asyncio.run(session())
    assert len(caplog.records) < 20, [r.getMessage() for r in caplog.records[:5]]


def test_bad_lines_are_logged_a_few_times_then_counted(caplog):
    async def session():
        server, _ = await _server()
        await _raw(server, b"X\n" * 500)
        await server.close()

    with caplog.at_level("INFO"):
        asyncio.run(session())
    messages = [r.getMessage() for r in caplog.records]
    assert sum("unknown command" in m for m in messages) == 5
    assert any("495 more unknown" in m for m in messages)
