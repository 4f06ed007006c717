"""Both robot servers reply byte for byte alike to any line (issue 27, item 9): the C server of
``robot/`` and the Python endpoint, generated lines included, NUL and control bytes refused
whole by both."""

from __future__ import annotations

import socket

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.robot_fixtures import Wheels
from twin.standin.loop_thread import LoopThread
from twin.standin.robot_server import RobotServerConfig, make_robot_server


@pytest.fixture(scope="module")
def servers(c_robot_server):
    """Both servers, up for the whole module (timeout 60 s: nothing expires mid-example)."""
    with LoopThread() as loop:
        made = {}
        for kind in ("python", "c"):
            wheels = Wheels()
            server = make_robot_server(kind, wheels.set, wheels.read,
                                       RobotServerConfig(port=0, timeout_ms=60_000))
            loop.run(server.start())
            made[kind] = (server, wheels)
        yield made
        for server, _ in made.values():
            loop.run(server.close())


def exchange(port: int, payload: bytes) -> bytes:
    """Send ``payload``, close the sending side, read every reply until the server closes."""
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as sock:
        sock.sendall(payload)
        sock.shutdown(socket.SHUT_WR)
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    return data


def both(servers, payload: bytes) -> tuple[bytes, bytes]:
    return tuple(exchange(servers[k][0].port, payload) for k in ("python", "c"))  # type: ignore


@pytest.mark.parametrize("payload", [
    b"D,500,500\x00junk\n", b"T,0\x00,5\n", b"\x00\n", b"D,1,1\x7f\n", b"D,1,1\r\r\n",
    b"\x0bD,1,1\n", b"D,'1',0\n", b"D,\"1\",0\n", b"D,\\,0\n", b"T,abcdefghijklmnopqrstuvwxyz\n",
    b"Q" * 30 + b"\n", b"D" * 64 + b"\r\n" + b"E\n", b"D" * 65 + b"\nE\n",
])
def test_nul_control_bytes_and_echoed_fields_agree(servers, payload):
    python, c = both(servers, payload)
    assert c == python
    for _, wheels in servers.values():
        assert (500, 500) not in wheels.calls  # the part before a NUL was not executed


def test_a_nul_byte_refuses_the_whole_line(servers):
    python, c = both(servers, b"D,500,500\x00junk\nT,0\x00,5\n")
    assert python == c == (b"!,syntax,control byte 0x00: commands are printable ASCII\n" * 2)


LINE = st.lists(st.sampled_from(
    ["D", "E", "S", "B", "T", "X", "d", ",", ",", "1", "0", "9", "-", "+", "1200", "60000", " ",
     "\t", "\r", "\x00", "\x01", "\x7f", "\xff", "'", '"', "\\", ".", "x"]), max_size=25
).map(lambda parts: "".join(parts).encode("latin-1"))


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(LINE, min_size=1, max_size=6))
def test_generated_lines_get_the_same_bytes_from_both_servers(servers, lines):
    payload = b"".join(line + b"\n" for line in lines)
    python, c = both(servers, payload)
    assert c == python


class FailingWheels(Wheels):
    """Wheels whose first set fails (a libkhepera call returning < 0)."""

    def __init__(self, failures: int) -> None:
        super().__init__()
        self.failures = failures

    def set(self, left: int, right: int) -> None:
        if self.failures > 0:
            self.failures -= 1
            raise OSError("kh4_set_speed returned -1")
        super().set(left, right)


@pytest.mark.parametrize(("python_failures", "c_failures"), [(1, "set@2"), (4, "set@2-5")])
def test_a_failing_set_gets_the_same_reply_from_both_servers(c_robot_server, python_failures,
                                                            c_failures):
    """The C server on the shim with KH4_SHIM_FAIL, the Python endpoint with a callback that
    raises: the same ``!,robot,...`` bytes (set #1 of the C server is its stop at start)."""
    payload = b"D,300,300\nE\n"
    with LoopThread() as loop:
        python = make_robot_server("python", FailingWheels(python_failures).set, lambda: (0, 0),
                                   RobotServerConfig(port=0, timeout_ms=60_000))
        c = make_robot_server("c", Wheels().set, lambda: (0, 0),
                              RobotServerConfig(port=0, timeout_ms=60_000))
        c.env = {"KH4_SHIM_FAIL": c_failures}
        for server in (python, c):
            loop.run(server.start())
        try:
            replies = [exchange(server.port, payload) for server in (python, c)]
        finally:
            for server in (python, c):
                loop.run(server.close())
    assert replies[0] == replies[1]
    assert replies[0].startswith(b"!,robot,kh4_set_speed failed")
