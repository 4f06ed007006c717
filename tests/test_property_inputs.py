"""Property tests (Hypothesis): generated TOML, overrides and byte strings thrown at the scenario
and sweep loaders and at both servers on real loopback sockets. The outcome is always a
refusal the CLI turns into exit 2 (``ScenarioError``, ``ScenarioFileError``) or a valid result,
and on the sockets a protocol reply; never an exception escaping, never a dead server."""

from __future__ import annotations

import asyncio
import contextlib
import struct
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.clock import VirtualClock
from twin.errors import ScenarioError, ScenarioFileError
from twin.paths import DEFAULT_SCENARIO
from twin.qtm import protocol as qp
from twin.qtm.server import QtmServer, QtmServerConfig
from twin.scenario import load_scenario, read_toml
from twin.scenario.schema import SCHEMA
from twin.standin.robot_server import RobotServer, RobotServerConfig
from twin.sweeps.spec import check_runs, expand, load_sweep

REFUSALS = (ScenarioError, ScenarioFileError)
FAST = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

DOTTED = [f"{s}.{k}" if s else k for s, keys in SCHEMA.items() for k in keys]
scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, -1.0, 1e-12, 1e-7, 1e9, 1e12, 1e300, 150.0, 0.002, 0.5]),
    st.text(max_size=12),
)
values = st.one_of(scalars, st.lists(scalars, max_size=3),
                   st.lists(st.lists(st.floats(-1e3, 1e3), max_size=3), max_size=3))
keys = st.one_of(st.sampled_from(DOTTED), st.text(min_size=1, max_size=10))


def scenario_dict(changes: dict) -> dict:
    raw = read_toml(DEFAULT_SCENARIO)
    for dotted, value in changes.items():
        section, _, key = dotted.rpartition(".")
        table = raw if not section else raw.setdefault(section, {})
        if isinstance(table, dict):
            table[key] = value
    return raw


@FAST
@given(changes=st.dictionaries(keys, values, max_size=4))
def test_generated_scenario_files_load_or_are_refused(tmp_path, changes):
    path = tmp_path / "s.toml"
    try:
        text = tomli_w.dumps(scenario_dict(changes))
    except (TypeError, ValueError, UnicodeEncodeError):
        return  # not representable as TOML: nothing a user could write
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with contextlib.suppress(REFUSALS):
        load_scenario(path)


@FAST
@given(data=st.binary(max_size=400))
def test_byte_strings_as_scenario_and_sweep_files_are_refused(tmp_path, data):
    path = tmp_path / "b.toml"
    path.write_bytes(data)
    for loader in (load_scenario, load_sweep):
        with contextlib.suppress(REFUSALS):
            loader(path)


@FAST
@given(items=st.lists(st.one_of(
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from([*DOTTED, "expect.safe", "expect.x.y"]),
              st.one_of(st.text(max_size=15), st.sampled_from(
                  ["1e400", "-0", "nan", "inf", "[[0, 1e9]]", "{min=1}", "true", '"x/../y"']))),
    st.text(max_size=20),
    st.text(alphabet=st.characters(min_codepoint=0xDC80, max_codepoint=0xDCFF), max_size=3),
), max_size=4))
def test_generated_overrides_load_or_are_refused(items):
    with contextlib.suppress(REFUSALS):
        load_scenario(DEFAULT_SCENARIO, items)


sweep_tables = st.dictionaries(st.sampled_from([*DOTTED, "seed", "nope.key"]), values,
                               max_size=2)


@FAST
@given(runs=st.one_of(st.integers(-5, 10**18), st.floats(), st.text(max_size=3)),
       seed=st.one_of(st.integers(-5, 2**64), st.booleans()),
       name=st.one_of(st.text(max_size=10), st.sampled_from(["..", "../x", "/abs", "ok"])),
       fixed=sweep_tables, grid=sweep_tables, random=sweep_tables)
def test_generated_sweep_files_load_or_are_refused(tmp_path, runs, seed, name, fixed, grid,
                                                   random):
    data = {"base": str(DEFAULT_SCENARIO), "runs": runs, "seed": seed, "name": name,
            "set": {**fixed, "duration_s": 0.5}, "grid": grid, "random": random}
    path = tmp_path / "w.toml"
    try:
        path.write_text(tomli_w.dumps(data), encoding="utf-8")
    except (TypeError, ValueError, UnicodeEncodeError):
        return
    try:
        spec = load_sweep(path)
        if spec.total_runs <= 8:
            check_runs(spec, expand(spec))
    except REFUSALS:
        pass


# ----------------------------------------------------------------------------- the servers


class Wheels:
    def __init__(self) -> None:
        self.speeds = (0, 0)

    def set(self, left: int, right: int) -> None:
        self.speeds = (left, right)


def against_servers(session):
    """``await session(robot, qtm)`` with fresh robot and QTM servers, in virtual time (the
    wait for a quiet line costs no wall time)."""
    clock = VirtualClock()

    async def main():
        wheels = Wheels()
        robot = RobotServer(wheels.set, lambda: wheels.speeds, RobotServerConfig(port=0),
                            clock=clock)
        qtm = QtmServer(QtmServerConfig(port=0, body_names=("khepera",), frequency_hz=100.0),
                        clock=clock)
        await robot.start()
        await qtm.start()
        try:
            return await session(robot, qtm)
        finally:
            await robot.close()
            await qtm.close()

    return clock.run(main())


async def _exchange(port: int, payload: bytes, quiet_s: float = 0.08) -> bytes:
    """Send ``payload``; everything the server sends until it closes or is quiet for
    ``quiet_s`` [s] (at most 2 s)."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    received = b""
    try:
        writer.write(payload)
        await writer.drain()
    except OSError:  # the server closed on us mid-send (toolong, packet size)
        writer.close()
        return received
    end = asyncio.get_running_loop().time() + 2.0
    while asyncio.get_running_loop().time() < end:
        try:
            chunk = await asyncio.wait_for(reader.read(65536), quiet_s)
        except (asyncio.TimeoutError, OSError):
            break
        if not chunk:
            break
        received += chunk
    writer.close()
    return received


REPLY_LETTERS = set("dsebt!")


@settings(max_examples=25, deadline=None)
@given(payload=st.one_of(
    st.binary(max_size=300),
    st.lists(st.sampled_from([b"D,300,300", b"E", b"S", b"B", b"T,0", b"T,99999", b"D,1e3,0",
                              b"D,-1200,1200", b"\xff\xfe", b"x" * 70, b"", b"D,,", b"T,-1"]),
             max_size=20).map(lambda parts: b"\n".join(parts) + b"\n"),
))
def test_robot_endpoint_answers_every_line_with_a_reply(payload):
    async def session(robot, _qtm):
        return await _exchange(robot.port, payload), await _exchange(robot.port, b"B\n")

    replies, fresh = against_servers(session)
    for line in replies.split(b"\n")[:-1]:
        assert line[:1].decode("ascii", "replace") in REPLY_LETTERS, line
    assert fresh == b"b,1,khepera-twin\n"


def _packets(data: bytes) -> list[tuple[int, bytes]]:
    out, pos = [], 0
    while pos + 8 <= len(data):
        size, kind = struct.unpack_from("<II", data, pos)
        assert size >= 8 and kind in {int(k) for k in qp.PacketType}
        out.append((kind, data[pos + 8:pos + size]))
        pos += size
    return out


@settings(max_examples=25, deadline=None)
@given(payload=st.one_of(
    st.binary(max_size=300),
    st.lists(st.sampled_from(["Version 1.25", "version 9", "GetParameters 6d", "StreamFrames",
                              "StreamFrames Frequency:0 6d", "ByteOrder", "Take control",
                              "GetCurrentFrame 6d", "QTMVersion", "\x00\xff", "x" * 300]),
             max_size=6).map(lambda cmds: b"".join(qp.encode_command(c) for c in cmds)),
    st.builds(lambda size, kind, body: struct.pack("<II", size, kind) + body,
              st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), st.binary(max_size=64)),
))
def test_qtm_server_answers_with_packets_and_survives(payload):
    async def session(_robot, qtm):
        return await _exchange(qtm.port, payload), await _exchange(qtm.port, b"")

    replies, fresh = against_servers(session)
    packets = _packets(replies)
    assert packets and packets[0][1].startswith(qp.WELCOME.encode())
    fresh = _packets(fresh)
    assert fresh and fresh[0][1].startswith(qp.WELCOME.encode())


def test_the_property_tests_see_a_refusal_and_a_success():
    """The properties above cannot pass vacuously: each outcome occurs."""
    assert load_scenario(DEFAULT_SCENARIO).name
    with pytest.raises(ScenarioError):
        load_scenario(DEFAULT_SCENARIO, ["physics.timestep_s=1e-10"])
    with pytest.raises(ScenarioFileError):
        load_scenario(Path("/proc/none.toml"))
