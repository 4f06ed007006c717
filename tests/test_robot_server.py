"""Robot endpoint and client over real loopback sockets: commands, safety stops, bad clients.

The Python endpoint runs in virtual time (server and clients on one ``VirtualClock`` loop: its
timeouts are exact and cost no wall time); the robot's C server is a process with its own clock,
so the tests of it run on the wall clock.
"""

from __future__ import annotations

import asyncio
import socket

import pytest

from twin.clock import WALL, VirtualClock, VirtualTimeLoop, elapse
from twin.lab import robot_protocol as rp
from twin.lab.robot_client import RobotClient, send_stop_blocking
from twin.standin.loop_thread import LoopThread
from twin.standin.robot_server import RobotServer, RobotServerConfig, make_robot_server


class Wheels:
    """A stand-in wheel pair that records every set-point (and when, on ``clock``)."""

    def __init__(self, clock=WALL) -> None:
        self.clock = clock
        self.calls: list[tuple[int, int]] = []
        self.times: list[float] = []
        self.speeds = (0, 0)

    def set(self, left: int, right: int) -> None:
        self.calls.append((left, right))
        self.times.append(self.clock.now())
        self.speeds = (left, right)

    def read(self) -> tuple[int, int]:
        return self.speeds


@pytest.fixture(params=["python", "c"])
def kind(request) -> str:
    """Every test runs against the Python endpoint and against the robot's own C server."""
    if request.param == "c":
        request.getfixturevalue("c_robot_server")
    return request.param


def run(kind: str, session):
    """``await session()`` in virtual time for the Python endpoint, on the wall clock for C."""
    return VirtualClock().run(session()) if kind == "python" else asyncio.run(session())


def _clock():
    """The running loop's clock: its VirtualClock, or the wall clock."""
    loop = asyncio.get_running_loop()
    return loop.clock if isinstance(loop, VirtualTimeLoop) else WALL


async def _server(kind: str, timeout_ms: int = 60_000, **kw) -> tuple[RobotServer, Wheels]:
    wheels = Wheels(_clock())
    server = make_robot_server(kind, wheels.set, wheels.read,
                               RobotServerConfig(port=0, timeout_ms=timeout_ms, **kw), wheels.clock)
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


def test_commands_and_replies(kind):
    async def session():
        server, wheels = await _server(kind)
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

    run(kind, session)


def test_bad_lines_get_error_replies_and_the_connection_stays(kind):
    async def session():
        server, wheels = await _server(kind)
        reply = await _raw(server, b"FLY\nD,5000,0\n\xff\xfe\n\nD,10,20\r\nE\n")
        await _still_works(server)
        await server.close()
        return reply, wheels

    reply, wheels = run(kind, session)
    lines = reply.decode().splitlines()
    assert lines[0].startswith("!,unknown,")
    assert lines[1].startswith("!,range,")
    assert lines[2].startswith("!,syntax,")
    assert lines[3:] == ["d", "e,10,20"]
    assert (10, 20) in wheels.calls


def test_overlong_line_closes_that_connection_only(kind):
    async def session():
        server, _ = await _server(kind)
        reply = await _raw(server, b"D" * 10_000)
        await _still_works(server)
        assert server.errors >= 1
        await server.close()
        return reply

    assert run(kind, session).startswith(b"!,toolong,")


def test_command_timeout_stops_the_wheels(kind):
    async def session():
        server, wheels = await _server(kind, timeout_ms=100)
        client = await RobotClient.connect("127.0.0.1", server.port)
        for _ in range(5):  # commands faster than the timeout keep it moving
            await client.set_speeds(200, 200)
            await elapse(0.03)
        assert wheels.speeds == (200, 200) and server.timeouts == 0
        await elapse(0.3)
        assert wheels.speeds == (0, 0) and server.timeouts == 1
        await client.close()
        await server.close()

    run(kind, session)


def test_commanding_client_vanishing_stops_the_wheels_others_do_not(kind):
    async def session():
        server, wheels = await _server(kind)
        driver = await RobotClient.connect("127.0.0.1", server.port)
        watcher = await RobotClient.connect("127.0.0.1", server.port)
        await driver.set_speeds(400, 400)
        await watcher.read_speeds()
        await watcher.close()
        await elapse(0.1)
        assert wheels.speeds == (400, 400)
        sock = driver._writer.get_extra_info("socket")
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\1\0\0\0\0\0\0\0")
        driver._writer.transport.abort()  # vanish without a goodbye
        await elapse(0.1)
        assert wheels.speeds == (0, 0)
        await _still_works(server)
        await server.close()

    run(kind, session)


def test_ten_clients_and_the_eleventh_is_busy(kind):
    async def session():
        server, _ = await _server(kind)
        clients = [await RobotClient.connect("127.0.0.1", server.port) for _ in range(10)]
        await asyncio.gather(*(c.read_speeds() for c in clients))
        extra = await RobotClient.connect("127.0.0.1", server.port)
        with pytest.raises(rp.RobotProtocolError) as info:
            await extra.read_speeds()
        assert info.value.code == "busy"
        for c in clients:
            await c.close()
        await extra.close()
        await elapse(0.1)
        await _still_works(server)
        await server.close()

    run(kind, session)


def test_blocking_stop_from_another_thread(kind):
    with LoopThread() as loop:
        server, wheels = loop.run(_server(kind))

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


PARITY_PAYLOAD = (b"B\nT,500\nD,300,280\nE\nD,1500,0\nD,-1201,0\nD,0,1201\nFLY\nd,1,1\nD,1.5,0\n"
                  b"D,0x10,0\nD,,\nD,1\nD,1,2,3\nE,1\nS,0\nT,-1\nT,60001\nT,1234567\n   \n\n"
                  b"  D , +12 , -0 \r\nT,0\nB,1\n\xc3\xa9\nX,\xff\nE\nS\n")


def test_both_servers_reply_byte_for_byte_alike():
    """The C server's replies equal the Python reference's, error texts included."""
    async def replies(kind: str) -> tuple[bytes, list[tuple[int, int]]]:
        server, wheels = await _server(kind)
        data = await _raw(server, PARITY_PAYLOAD)
        await server.close()
        return data, wheels.calls

    python = VirtualClock().run(replies("python"))
    c = asyncio.run(replies("c"))
    assert python[0].count(b"\n") == 26
    assert c[0] == python[0]
    assert c[1] == [(0, 0), *python[1]]  # the C server also stops the wheels at start


@pytest.mark.usefixtures("c_robot_server")
def test_c_server_only_the_commanding_client_loosens_its_timeout():
    """Issue 17: A sends T,300 and D,300,300, then goes silent; B's T,0 must not keep the
    wheels turning (B's T applies to B's own commands)."""
    async def session():
        server, wheels = await _server("c", timeout_ms=1000)
        a = await RobotClient.connect("127.0.0.1", server.port)
        b = await RobotClient.connect("127.0.0.1", server.port)
        await a.set_command_timeout(0.3)
        await a.set_speeds(300, 300)
        await b.set_command_timeout(0.0)
        await b.close()
        await elapse(0.15)
        moving_before = wheels.speeds
        await elapse(0.4)
        stopped = wheels.speeds, server.timeouts
        await a.close()
        await server.close()
        return moving_before, stopped

    moving_before, (speeds, timeouts) = asyncio.run(session())
    assert moving_before == (300, 300)
    assert speeds == (0, 0) and timeouts == 1


@pytest.mark.parametrize("bad", ["0", "-5", "60001", "1e3", ""])
def test_c_server_refuses_a_non_positive_own_timeout(c_robot_server, bad):
    import subprocess

    done = subprocess.run([str(c_robot_server), "--port", "0", "--timeout-ms", bad],
                          capture_output=True, text=True, timeout=5, check=False)
    assert done.returncode == 2
    assert f"--timeout-ms = {bad}: must be an integer in [1, 60000]" in done.stderr


@pytest.mark.usefixtures("c_robot_server")
def test_c_server_stops_the_wheels_when_terminated():
    async def session():
        server, wheels = await _server("c")
        client = await RobotClient.connect("127.0.0.1", server.port)
        await client.set_speeds(500, -500)
        assert wheels.speeds == (500, -500)
        await server.close()  # SIGTERM
        await client.close()
        return wheels.calls

    calls = asyncio.run(session())
    assert calls[0] == (0, 0) and calls[-1] == (0, 0) and (500, -500) in calls


def test_only_the_commanding_client_sets_the_timeout_in_force():
    """Issue 17 case 4: A sends T,300 and D and goes silent; B sends T,0 and leaves: the wheels
    stop 300 ms after A's last D all the same."""
    async def session():
        server, wheels = await _server("python", timeout_ms=1000)
        a = await RobotClient.connect("127.0.0.1", server.port)
        b = await RobotClient.connect("127.0.0.1", server.port)
        await a.set_command_timeout(0.3)
        await a.set_speeds(300, 300)
        start = server.clock.now()
        await b.set_command_timeout(0.0)  # B's own; A commands, so A's 300 ms stays in force
        assert server.timeout_ms == 300
        await b.close()
        await elapse(2.0)
        assert wheels.speeds == (0, 0) and server.timeouts == 1
        assert wheels.calls[-1] == (0, 0)
        assert wheels.times[-1] - start == pytest.approx(0.3, abs=1e-3)
        await a.close()
        await server.close()

    run("python", session)


def test_a_client_timeout_applies_to_its_own_commands():
    async def session():
        server, wheels = await _server("python", timeout_ms=100)
        b = await RobotClient.connect("127.0.0.1", server.port)
        await b.set_command_timeout(0.5)
        await b.set_speeds(200, 200)
        await elapse(0.49)  # past the server's 100 ms, within B's own 500 ms
        assert wheels.speeds == (200, 200) and server.timeouts == 0
        await elapse(0.02)
        assert wheels.speeds == (0, 0) and server.timeouts == 1
        await b.close()
        await server.close()

    run("python", session)


def test_idle_connections_are_closed_and_free_their_slots():
    """Slowloris (issue 27, 18): ten connections that never send a whole line hold every slot
    only until the idle timeout; the commanding connection is kept while it commands."""
    async def session():
        server, wheels = await _server("python", timeout_ms=60_000, idle_timeout_s=5.0)
        driver = await RobotClient.connect("127.0.0.1", server.port)
        await driver.set_speeds(100, 100)  # then silent: its 60 s command timeout is in force
        idle = [await asyncio.open_connection("127.0.0.1", server.port) for _ in range(9)]
        idle[0][1].write(b"D,1")  # a line begun, never ended
        busy = await _raw(server, b"B\n")
        start = server.clock.now()
        for reader, _ in idle:
            assert await reader.read(1) == b""
        closed_after_s = server.clock.now() - start
        await _still_works(server)
        await elapse(32.5)
        assert wheels.speeds == (100, 100)  # the commanding connection is still there
        idle_closes = server.idle_closes
        await driver.close()
        await server.close()
        return busy, closed_after_s, idle_closes

    busy, closed_after_s, idle_closes = run("python", session)
    assert busy.startswith(b"!,busy,")
    assert closed_after_s == pytest.approx(5.0, abs=0.01) and idle_closes == 9


def test_the_c_server_closes_idle_connections_too(c_robot_server):
    """Slowloris on the robot's own C server (issue 27, 18): connections that never send a
    whole line are closed after --idle-timeout-ms and free their slots (wall clock: the C server
    keeps its own time); the commanding connection is spared."""
    async def session():
        server, wheels = await _server("c", timeout_ms=60_000, idle_timeout_s=0.3)
        driver = await RobotClient.connect("127.0.0.1", server.port)
        await driver.set_speeds(100, 100)
        idle = [await asyncio.open_connection("127.0.0.1", server.port) for _ in range(9)]
        idle[0][1].write(b"D,1")  # a line begun, never ended
        ends = [await asyncio.wait_for(reader.read(1), 10) for reader, _ in idle]
        after = await _raw(server, b"B\n")  # a slot is free again
        speeds = wheels.speeds
        await driver.close()
        await server.close()
        return ends, after, speeds

    ends, after, speeds = run("c", session)
    assert ends == [b""] * 9
    assert after.startswith(b"b,") and speeds == (100, 100)


@pytest.mark.parametrize("timeout_ms", [0, -5, 60_001, True])
def test_the_server_timeout_must_be_positive(timeout_ms):
    from twin.errors import ScenarioError

    with pytest.raises(ScenarioError) as info:
        RobotServerConfig(port=0, timeout_ms=timeout_ms)
    assert info.value.key == "--robot-timeout-ms"


def test_a_client_that_pipelines_and_leaves_costs_a_few_log_lines(caplog):
    """Issue 17 case 11: 200 000 pipelined E, then a reset: no line per unsent reply."""
    async def session():
        server, _ = await _server("python")
        _, writer = await asyncio.open_connection("127.0.0.1", server.port)
        writer.write(b"E\n" * 200_000)
        await writer.drain()
        sock = writer.get_extra_info("socket")
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\1\0\0\0\0\0\0\0")
        writer.transport.abort()
        await elapse(0.5)
        await _still_works(server)
        await server.close()

    with caplog.at_level("INFO"):
        run("python", session)
    assert len(caplog.records) < 20, [r.getMessage() for r in caplog.records[:5]]


def test_bad_lines_are_logged_a_few_times_then_counted(caplog):
    async def session():
        server, _ = await _server("python")
        await _raw(server, b"X\n" * 500)
        await server.close()

    with caplog.at_level("INFO"):
        run("python", session)
    messages = [r.getMessage() for r in caplog.records]
    assert sum("unknown command" in m for m in messages) == 5
    assert any("495 more unknown" in m for m in messages)
