"""Lab scripts written with Qualisys' stock ``qtm_rt`` client against ``twin serve`` (in this
process, in virtual time: the scripts' sleeps and the server's pacing take no wall time).

Each test does what one of the SDK's examples does (only host, port and body name changed; sleeps
shortened): the basic example (3D stream), the 6DOF streaming example (TakeControl, Load, Start
RTFromFile, 6D), the control example (Start, Capture Started, Stop, Capture Stopped, Save) and
the asyncio-everything example (protocol 1.18, twice round, discovery replaced by the address),
plus the lab script of the issue (6D + 6DEuler + 3D during a capture) and a client pinned to 1.19.
"""

from __future__ import annotations

import asyncio
import math
import xml.etree.ElementTree as ET

import pytest
import qtm_rt

from twin.clock import VirtualClock, elapse
from twin.paths import DEFAULT_SCENARIO
from twin.qtm.markers import KHEPERA_CAP_MM
from twin.scenario import load_scenario
from twin.standin.serve import ServeConfig, TwinServer

BODY = "khepera"
OFF_GRID_S = 0.000_313_7
"""Added to a script's sleep before ``stream_frames_stop`` [s]. ``stream_frames`` returns with
the first frame, so a sleep of whole frame periods ends as the next frame is sent; the stock
client then hands that frame (sent before its StreamFrames Stop arrived) to its next command as
the reply. Real time rarely lines up so exactly; virtual time always does."""


@pytest.fixture
def serve(tmp_path):
    """``serve(session, **config)``: ``twin serve`` of the default scenario (30 s) in this
    process, in virtual time, QTM ``Save`` writing to ``tmp_path``; returns ``await
    session(server)`` (the client's sleeps and waits take no wall time)."""

    def run(session, **config):
        clock = VirtualClock()
        scenario = load_scenario(DEFAULT_SCENARIO, ["duration_s=30"])

        async def main():
            server = TwinServer(scenario, ServeConfig(qtm_port=0, robot_port=0, linger_s=0.2,
                                                      save_dir=tmp_path, **config), clock)
            await server.start()
            playing = asyncio.get_running_loop().create_task(server.run())
            try:
                return await session(server)
            finally:
                playing.cancel()
                await server.close()

        return clock.run(main())

    return run


def body_index(xml_string: bytes) -> dict[str, int]:
    """The 6DOF example's create_body_index."""
    names = ET.fromstring(xml_string).findall("*/Body/Name")
    return {b.text.strip(): i for i, b in enumerate(names)}


def test_basic_example_streams_3d_markers(serve):

    async def basic(server):
        port = server.qtm_port
        connection = await qtm_rt.connect("127.0.0.1", port)
        got = []
        await connection.stream_frames(components=["3d"], on_packet=got.append)
        await elapse(0.5)
        connection.disconnect()
        return got

    got = serve(basic)
    assert len(got) >= 30
    header, markers = got[-1].get_3d_markers()
    assert header.marker_count == len(KHEPERA_CAP_MM) == len(markers)
    assert sum(not math.isnan(m.x) for p in got for m in p.get_3d_markers()[1]) > 0.9 * 4 * len(got)


def test_6dof_example_take_control_load_rtfromfile(serve):

    async def six_dof(server):
        port = server.qtm_port
        connection = await qtm_rt.connect("127.0.0.1", port)
        async with qtm_rt.TakeControl(connection, "password"):
            loaded = await connection.load("Demo.qtm")
            started = await connection.start(rtfromfile=True)
        xml_string = await connection.get_parameters(parameters=["6d"])
        index = body_index(xml_string)
        enabled = sum(e.text == "true" for e in ET.fromstring(xml_string).findall("*/Body/Enabled"))
        got = []
        await connection.stream_frames(components=["6d"], on_packet=got.append)
        await elapse(0.5)
        await connection.stream_frames_stop()
        connection.disconnect()
        return loaded, started, index, enabled, got

    loaded, started, index, enabled, got = serve(six_dof)
    assert (loaded, started) == (b"Measurement loaded", b"Starting RT from file")
    assert index == {BODY: 0} and enabled == 1
    first, last = (p.get_6d()[1][index[BODY]][0] for p in (got[0], got[-1]))
    assert first.z == pytest.approx(58.0, abs=2.0) and last.z == pytest.approx(58.0, abs=2.0)
    assert math.hypot(last.x - first.x, last.y - first.y) > 10.0  # RT from file plays the scenario
    assert got[0].framenumber <= 10  # RT from file restarts the capture clock


def test_control_example_capture_stop_save(serve, tmp_path):

    async def control(server):
        port = server.qtm_port
        connection = await qtm_rt.connect("127.0.0.1", port)
        async with qtm_rt.TakeControl(connection, "password"):
            state = await connection.get_state()
            if state != qtm_rt.QRTEvent.EventConnected:
                await connection.new()
                await connection.await_event(qtm_rt.QRTEvent.EventConnected, timeout=10)
            await connection.start()
            await connection.await_event(qtm_rt.QRTEvent.EventCaptureStarted, timeout=10)
            await elapse(1.0)
            await connection.stop()
            await connection.await_event(qtm_rt.QRTEvent.EventCaptureStopped, timeout=10)
            saved = await connection.save("Demo.qtm")
            stopped_state = await connection.get_state()
        connection.disconnect()
        return state, saved, stopped_state

    state, saved, stopped_state = serve(control)
    assert state == qtm_rt.QRTEvent.EventConnected
    assert saved == b"Measurement saved"
    assert stopped_state == qtm_rt.QRTEvent.EventCaptureStopped
    lines = (tmp_path / "Demo_6d.tsv").read_text().splitlines()
    frames = int(lines[0].split("\t")[1])
    assert 100 <= frames <= 250  # 0.2 s (the event's delay) + 1 s of sleep + Stop, at 100 Hz
    header = lines.index(next(line for line in lines if line.startswith("Frame\t")))
    rows = [line.split("\t") for line in lines[header + 1:]]
    assert len(rows) == frames and [r[0] for r in rows] == [str(i) for i in range(1, frames + 1)]
    assert rows[1][1] == "0.01000"
    assert math.hypot(float(rows[0][2]) - 1000.0, float(rows[0][3]) - 800.0) < 100.0


async def _everything_round(port: int, events: list) -> dict:
    """One round of the SDK's asyncio_everything example."""
    seen: dict = {}
    connection = await qtm_rt.connect("127.0.0.1", port, version="1.18", on_event=events.append)
    assert connection is not None
    await connection.get_state()
    await connection.byte_order()
    async with qtm_rt.TakeControl(connection, "password"):
        result = await connection.close()
        seen["close"] = result
        if result == b"Closing connection":
            await connection.await_event(qtm_rt.QRTEvent.EventConnectionClosed)
        await connection.load("Demo.qtm")
        await connection.start(rtfromfile=True)
        seen["current"] = (await connection.get_current_frame(components=["3d"])).get_3d_markers()
        queue: asyncio.Queue = asyncio.Queue()
        with pytest.raises(qtm_rt.QRTCommandException):  # refused by the client library
            await connection.stream_frames(components=["incorrect"], on_packet=queue.put_nowait)
        with pytest.raises(qtm_rt.QRTCommandException) as refused:  # refused by the twin
            await connection.stream_frames(components=["2d"], on_packet=queue.put_nowait)
        seen["refused"] = refused.value.value
        await connection.stream_frames(components=["3d"], on_packet=queue.put_nowait)
        await elapse(0.3)
        await connection.byte_order()
        await elapse(0.3 + OFF_GRID_S)
        await connection.stream_frames_stop()
        seen["streamed"] = queue.qsize()
        seen["params"] = await connection.get_parameters(parameters=["3d"])
        await connection.stop()
        seen["after_stop"] = await connection.await_event(timeout=5)
        await connection.new()
        await connection.await_event(qtm_rt.QRTEvent.EventConnected, timeout=5)
        await connection.start()
        await connection.await_event(qtm_rt.QRTEvent.EventWaitingForTrigger, timeout=5)
        await connection.trig()
        await connection.await_event(qtm_rt.QRTEvent.EventCaptureStarted, timeout=5)
        await elapse(0.3)
        await connection.set_qtm_event()
        await elapse(0.001)
        await connection.set_qtm_event("with_label")
        await elapse(0.3)
        await connection.stop()
        await connection.await_event(qtm_rt.QRTEvent.EventCaptureStopped, timeout=5)
        seen["saved"] = await connection.save(r"measurement.qtm")
        await elapse(1.0)  # the example sleeps 3 s here: time for the Saved event
        seen["final_close"] = await connection.close()
    connection.disconnect()
    return seen


def test_asyncio_everything_example_twice_round(serve, tmp_path):
    events: list = []

    async def everything(server):
        port = server.qtm_port
        return [await _everything_round(port, events) for _ in range(2)]

    first, second = serve(everything, wait_for_trigger=True)
    assert first["close"] == b"Closing connection" and second["close"] == b"No connection to close"
    assert len(first["current"][1]) == 4 and first["streamed"] >= 30
    assert b"2d is not available" in first["refused"]
    assert first["params"].startswith(b"<QTM_Parameters_Ver_1.18><The_3D>")
    assert first["after_stop"] == qtm_rt.QRTEvent.EventRTfromFileStopped
    assert first["saved"] == b"Measurement saved"
    assert second["saved"] == b"Measurement saved as 'measurement_1.qtm'"
    assert first["final_close"] == b"Closing file"
    for event in (qtm_rt.QRTEvent.EventTrigger, qtm_rt.QRTEvent.EventCaptureSaved):
        assert events.count(event) == 2
    text = (tmp_path / "measurement_6d.tsv").read_text()
    assert "EVENT\tManual event\t" in text and "EVENT\twith_label\t" in text
    assert (tmp_path / "measurement_1_6d.tsv").exists()
