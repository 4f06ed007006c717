"""The robot's C server as K-Team's hardware wants it, on the libkhepera shim: the motor
controller configured at start, Idle and 0 at exit, every failing libkhepera call answered
(``KH4_SHIM_FAIL`` injects the failures), ``kh4_release`` once, the shim's prototypes
K-Team's, the ARM cross build; and who may connect (``--allow``) on both servers."""

from __future__ import annotations

import asyncio
import re
import shutil
import subprocess

import pytest

from tests.robot_fixtures import Wheels
from twin.clock import elapse
from twin.errors import CServerError, ScenarioError
from twin.lab import robot_protocol as rp
from twin.paths import REPO_ROOT
from twin.standin.robot_server import RobotServerConfig, make_robot_server
from twin.standin.robot_server_c import CRobotServer

pytestmark = pytest.mark.usefixtures("c_robot_server")

START = ["C,20", "P,10,5,1", "F,3,0,20,1,400", "M,1"]
"""kh4_SetPositionMargin(20), kh4_ConfigurePID(10, 5, 1), kh4_SetSpeedProfile(3, 0, 20, 1,
400) (K-Team's kh4server.c initMot), then kh4_SetMode(kh4RegSpeed)."""



async def _c_server(fail: str = "", **config) -> tuple[CRobotServer, Wheels]:
    wheels = Wheels()
    server = CRobotServer(wheels.set, wheels.read, RobotServerConfig(port=0, timeout_ms=60_000,
                                                                     **config))
    if fail:
        server.env = {"KH4_SHIM_FAIL": fail}
    await server.start()
    return server, wheels


async def _lines(port: int, payload: bytes) -> list[str]:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(payload)
    await writer.drain()
    replies = []
    for _ in range(payload.count(b"\n")):
        replies.append((await asyncio.wait_for(reader.readline(), 2.0)).decode())
    writer.close()
    return replies


def _log(server: CRobotServer) -> list[str]:
    return list(server._counters().lines)


def test_the_motor_controller_is_configured_at_start_and_idle_at_exit():
    async def session():
        server, wheels = await _c_server()
        at_start = list(server.motor_calls)
        assert await _lines(server.port, b"D,300,-300\n") == ["d\n"]
        await server.close()
        return at_start, server, wheels

    at_start, server, wheels = asyncio.run(session())
    assert at_start == START
    assert wheels.calls[0] == (0, 0) and wheels.calls[-1] == (0, 0)
    assert server.motor_calls == [*START, "M,0"]  # Idle at exit, after the stop
    releases = [line for line in server._log.lines if "kh4_release" in line]
    assert releases == ["kh4_shim: kh4_release #1"]  # once: by kh4_init's atexit
    assert server._process.returncode == 0


def test_a_failing_set_replies_robot_and_stops_the_wheels():
    async def session():
        server, wheels = await _c_server("set@2")  # set #1 is the stop at start
        replies = await _lines(server.port, b"D,300,300\nD,200,200\nE\n")
        calls = list(wheels.calls)
        await server.close()
        return replies, calls, server

    replies, calls, server = asyncio.run(session())
    assert replies == [f"!,robot,{rp.SET_FAILED_STOPPED}\n", "d\n", "e,200,200\n"]
    assert calls == [(0, 0), (0, 0), (200, 200)]  # the failed set, then the stop that took
    assert any("kh4_set_speed(300, 300) failed" in line for line in _log(server))


def test_a_failing_stop_is_retried_until_it_takes():
    async def session():
        server, wheels = await _c_server("set@2-5")  # the D and three stops fail
        replies = await _lines(server.port, b"D,300,300\n")
        for _ in range(100):  # the loop retries every 10 ms
            if len(wheels.calls) >= 2:
                break
            await elapse(0.01)
        calls = list(wheels.calls)
        await server.close()
        return replies, calls, server

    replies, calls, server = asyncio.run(session())
    assert replies == [f"!,robot,{rp.SET_FAILED_RETRYING}\n"]
    assert calls == [(0, 0), (0, 0)]  # the start's stop, then the retried stop (set #6)
    assert any("the retried stop took" in line for line in _log(server))


def test_a_failing_get_replies_robot_never_an_unfilled_reading():
    async def session():
        server, _ = await _c_server("get@1")
        replies = await _lines(server.port, b"D,100,50\nE\nE\n")
        await server.close()
        return replies

    assert asyncio.run(session()) == ["d\n", f"!,robot,{rp.GET_FAILED}\n", "e,100,50\n"]


@pytest.mark.parametrize(("fail", "line"), [
    ("mode@1", "kh4_SetMode(kh4RegSpeed) failed"),
    ("pid@1", "kh4_ConfigurePID(10, 5, 1) failed"),
    ("margin@1", "kh4_SetPositionMargin(20) failed"),
    ("profile@1", "kh4_SetSpeedProfile(3, 0, 20, 1, 400) failed"),
])
def test_a_failing_configuration_at_start_does_not_serve(fail, line):
    async def session():
        wheels = Wheels()
        server = CRobotServer(wheels.set, wheels.read, RobotServerConfig(port=0))
        server.env = {"KH4_SHIM_FAIL": fail}
        with pytest.raises(CServerError) as info:
            await server.start()
        return info.value, server

    error, server = asyncio.run(session())
    assert line in str(error) or any(line in x for x in server._log.lines)
    assert server.motor_calls[-1] == "M,0"  # still left idle
    assert server._process.returncode == 1


def test_a_failing_idle_at_exit_is_reported():
    async def session():
        server, _ = await _c_server("mode@2-4")
        await server.close()
        return server

    server = asyncio.run(session())
    assert any("kh4_SetMode(kh4RegIdle) failed 3 times" in line for line in server._log.lines)
    assert server._process.returncode == 1


@pytest.mark.parametrize("kind", ["python", "c"])
def test_an_address_not_allowed_gets_one_reply_and_a_log_line(kind, caplog):
    """From loopback, with an allowlist that excludes 127.0.0.1."""
    async def session():
        wheels = Wheels()
        server = make_robot_server(kind, wheels.set, wheels.read,
                                   RobotServerConfig(port=0, allow=("10.1.2.3", "fd00::7")))
        await server.start()
        reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
        writer.write(b"D,500,500\n")
        data = await asyncio.wait_for(reader.read(), 2.0)  # until the server closes
        writer.close()
        await elapse(0.05)
        log = _log(server) if kind == "c" else [r.getMessage() for r in caplog.records]
        await server.close()
        return data, wheels.calls, log

    with caplog.at_level("WARNING"):
        data, calls, log = asyncio.run(session())
    assert data == f"!,denied,{rp.DENIED}\n".encode()
    assert (500, 500) not in calls
    assert sum("not in --allow" in line for line in log) == 1


def test_loopback_is_allowed_by_default_and_listed_addresses_only_otherwise():
    default = RobotServerConfig()
    assert default.allows("127.0.0.1") and default.allows("::1")
    assert default.allows("::ffff:127.0.0.1") and not default.allows("192.168.1.20")
    lab = RobotServerConfig(allow=("192.168.1.20",))
    assert lab.allows("192.168.1.20") and lab.allows("::ffff:192.168.1.20")
    assert not lab.allows("127.0.0.1") and not lab.allows("192.168.1.21")
    with pytest.raises(ScenarioError, match="--allow"):
        RobotServerConfig(allow=("lab-pc",))


@pytest.mark.parametrize(("value", "message"), [
    ("lab-pc", "'lab-pc' is not a numeric IPv4 or IPv6 address"),
    (",", "give at least one address"),
])
def test_the_c_server_refuses_a_bad_allowlist(c_robot_server, value, message):
    done = subprocess.run([str(c_robot_server), "--port", "0", "--allow", value],
                          capture_output=True, text=True, timeout=5, check=False)
    assert done.returncode == 2 and message in done.stderr


KTEAM_DECLARATIONS = {
    # libkhepera 2.x src/knet.h
    "knet_open": "knet_dev_t * knet_open ( const char * device , int preferred_bus , int argc "
                 ", char * argv [ ] )",
    "knet_close": "void knet_close ( knet_dev_t * dev )",
    # libkhepera 2.x src/kb_khepera4.h
    "kh4_init": "int kh4_init ( int argc , char * argv [ ] )",
    "kh4_release": "void kh4_release ( void )",
    "kh4_SetMode": "int kh4_SetMode ( int , knet_dev_t * )",
    "kh4_SetPositionMargin": "int kh4_SetPositionMargin ( int , knet_dev_t * )",
    "kh4_ConfigurePID": "int kh4_ConfigurePID ( char , char , char , knet_dev_t * )",
    "kh4_SetSpeedProfile": "int kh4_SetSpeedProfile ( char , char , char , char , int , "
                           "knet_dev_t * )",
    "kh4_get_speed": "int kh4_get_speed ( int * , int * , knet_dev_t * )",
    "kh4_set_speed": "int kh4_set_speed ( int , int , knet_dev_t * )",
}
KTEAM_CONSTANTS = {"KNET_BUS_I2C": "0", "KNET_BUS_RS232": "2", "kh4RegIdle": "0",
                   "kh4RegSpeed": "1", "kh4RegSpeedProfile": "2", "kh4RegPosition": "3",
                   "kh4RegSOpenLoop": "4", "KH4_SPEED_TO_MM_S": "0.6781",
                   "KH4_PULSE_TO_MM": "0.006781", "KH4_TIME_BTWN": "10"}


def _tokens(text: str) -> str:
    return " ".join(re.findall(r"[A-Za-z_0-9]+|[^\sA-Za-z_0-9]", text))


def test_the_shims_prototypes_and_constants_are_k_teams():
    header = (REPO_ROOT / "robot" / "shim" / "khepera" / "khepera.h").read_text()
    declared = {}
    for match in re.finditer(r"extern ([^;]+);", header):
        text = _tokens(match.group(1))
        name = re.search(r"(\w+) \(", text).group(1)
        declared[name] = text
    assert declared == KTEAM_DECLARATIONS
    for name, value in KTEAM_CONSTANTS.items():
        assert re.search(rf"\b{name}\b\s*=?\s*{re.escape(value)}\b", header), name


@pytest.mark.skipif(shutil.which("arm-linux-gnueabi-gcc") is None,
                    reason="no ARM cross compiler (apt-get install gcc-arm-linux-gnueabi)")
def test_the_server_cross_compiles_for_the_robots_arm(tmp_path):
    done = subprocess.run(["make", "-s", "-C", str(REPO_ROOT / "robot"), "cross",
                           f"BUILD={tmp_path}"], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    for name in ("khepera_server.o", "khepera-server"):
        elf = (tmp_path / "cross" / name).read_bytes()[:20]
        assert elf[:4] == b"\x7fELF" and elf[4] == 1  # 32-bit
        assert int.from_bytes(elf[18:20], "little") == 40  # e_machine EM_ARM
