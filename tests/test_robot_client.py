"""RobotStream: pipelined wheel commands, replies read in the background, failures surfaced.

Against the Python endpoint in virtual time (its waits exact, no wall time), against the C
server (a process with its own clock) on the wall clock.
"""

from __future__ import annotations

import asyncio

import pytest

from tests.test_robot_server import _clock, run
from twin.clock import elapse
from twin.lab import robot_protocol as rp
from twin.lab.robot_client import RobotClient, RobotStream
from twin.standin.robot_server import RobotServerConfig, make_robot_server


@pytest.fixture(params=["python", "c"])
def kind(request) -> str:
    """Against the Python endpoint and against the robot's own C server."""
    if request.param == "c":
        request.getfixturevalue("c_robot_server")
    return request.param


async def _endpoint(kind: str):
    state = {"speeds": (0, 0)}
    server = make_robot_server(kind, lambda left, right: state.update(speeds=(left, right)),
                               lambda: state["speeds"],
                               RobotServerConfig(port=0, timeout_ms=60_000), _clock())
    await server.start()
    return server, state


def test_pipelined_commands_are_answered_in_order(kind):
    async def session():
        server, state = await _endpoint(kind)
        client = await RobotClient.connect("127.0.0.1", server.port)
        stream = RobotStream(client, clock=_clock())
        stream.start()
        for i in range(50):
            stream.send(i, -i)  # no waiting between sends
        stopped = await stream.stop()  # its reply comes after every earlier one
        stream.check()
        speeds, rtts = stream.speeds, len(stream.rtt_s)
        await stream.close()
        await client.close()
        await server.close()
        return speeds, rtts, stopped, state["speeds"]

    speeds, rtts, stopped, final = run(kind, session)
    assert speeds == (49, -49)
    assert rtts == 50
    assert stopped and final == (0, 0)


def test_a_refused_command_surfaces_at_check(kind):
    async def session():
        server, _ = await _endpoint(kind)
        client = await RobotClient.connect("127.0.0.1", server.port)
        stream = RobotStream(client, clock=_clock())
        stream.start()
        stream._write(rp.SetSpeeds(5000, 0), "d")  # bypasses the client-side types on purpose
        await elapse(0.2)
        with pytest.raises(rp.RobotProtocolError, match="range"):
            stream.check()
        assert not await stream.stop()  # the reader is gone: the caller must use a new socket
        await stream.close()
        await client.close()
        await server.close()

    run(kind, session)


def test_a_silent_robot_times_out_and_a_closed_one_is_reported(kind):
    async def session():
        silent = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
        port = silent.sockets[0].getsockname()[1]
        client = await RobotClient.connect("127.0.0.1", port)
        stream = RobotStream(client, reply_timeout_s=0.2, clock=_clock())
        stream.start()
        stream.send(100, 100)
        stream.check()  # not yet late
        await elapse(0.3)
        with pytest.raises(ConnectionError, match="not answered for 0.2 s"):
            stream.check()
        await stream.close()
        await client.close()
        silent.close()

        server, _ = await _endpoint(kind)
        client = await RobotClient.connect("127.0.0.1", server.port)
        stream = RobotStream(client, clock=_clock())
        stream.start()
        await server.close()
        await elapse(0.2)
        with pytest.raises(ConnectionError, match="closed the connection"):
            stream.check()
        await stream.close()
        await client.close()

    run(kind, session)
