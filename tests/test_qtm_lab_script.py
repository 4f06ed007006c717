"""A lab's own script, written with the stock ``qtm_rt`` client, against ``twin serve`` (in
this process, in virtual time).

Take control, New, Start, await Capture Started, stream 6D + 6DEuler + 3D, Stop, await Capture
Stopped, Save, await Capture Saved, release; a client pinned to protocol 1.19 that parses the 6D
parameters the way Qualisys' C++ SDK does below minor version 21; and the capture clock across
the start of the scenario clock (consecutive numbers, exact 10,000 us steps).
"""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET

import pytest
import qtm_rt

from tests.test_qtm_sdk_examples import OFF_GRID_S, serve  # noqa: F401  (the fixture)
from twin.clock import elapse
from twin.lab.robot_client import RobotClient
from twin.qtm.markers import KHEPERA_CAP_MM


def test_lab_script_capture_stream_6d_euler_3d_and_save(serve, tmp_path):  # noqa: F811
    events: list = []

    async def script(server):
        port = server.qtm_port
        connection = await qtm_rt.connect("127.0.0.1", port, on_event=events.append)
        replies = [await connection.take_control("")]
        replies.append(await connection.new())
        replies.append(await connection.start())
        await connection.await_event(qtm_rt.QRTEvent.EventCaptureStarted, timeout=5)
        got = []
        await connection.stream_frames(components=["6d", "6deuler", "3d"], on_packet=got.append)
        await elapse(1.0 + OFF_GRID_S)
        await connection.stream_frames_stop()
        replies.append(await connection.stop())
        await connection.await_event(qtm_rt.QRTEvent.EventCaptureStopped, timeout=5)
        replies.append(await connection.save("run1.qtm"))
        await connection.await_event(qtm_rt.QRTEvent.EventCaptureSaved, timeout=5)
        replies.append(await connection.release_control())
        with pytest.raises(qtm_rt.QRTCommandException) as refused:
            await connection.start()
        connection.disconnect()
        return replies, got, refused.value.value

    replies, got, refused = serve(script)
    assert replies == [b"You are now master", b"Already connected", b"Starting measurement",
                       b"Stopping measurement", b"Measurement saved",
                       b"You are now a regular client"]
    assert refused == b"You must be master to issue this command"
    assert events[-3:] == [qtm_rt.QRTEvent.EventCaptureStarted,
                           qtm_rt.QRTEvent.EventCaptureStopped, qtm_rt.QRTEvent.EventCaptureSaved]
    assert len(got) >= 50
    numbers = [p.framenumber for p in got]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
    assert all(p.timestamp == (p.framenumber - 1) * 10_000 for p in got)
    visible = 0
    for packet in got:
        (position, rotation), = packet.get_6d()[1]
        (euler_position, angles), = packet.get_6d_euler()[1]
        yaw = math.degrees(math.atan2(rotation.matrix[1], rotation.matrix[0]))
        assert abs(angles.a1) < 1.5 and abs(angles.a2) < 1.5  # roll, pitch: noise of 0.2 deg
        assert abs(math.remainder(angles.a3 - yaw, 360.0)) < 1e-3
        assert euler_position == position
        for marker, offset in zip(packet.get_3d_markers()[1], KHEPERA_CAP_MM, strict=True):
            if math.isnan(marker.x):
                continue
            visible += 1
            distance = math.dist((marker.x, marker.y, marker.z), (position.x, position.y,
                                                                  position.z))
            assert distance == pytest.approx(math.hypot(*offset), abs=2.0)
    assert visible > 0.9 * 4 * len(got)
    lines = (tmp_path / "run1_6d.tsv").read_text().splitlines()
    assert lines[0].startswith("NO_OF_FRAMES\t") and int(lines[0].split("\t")[1]) >= len(got)
    assert "BODY_NAMES\tkhepera" in lines


def test_client_pinned_to_1_19_parses_the_6d_parameters(serve):  # noqa: F811

    async def pinned(server):
        port = server.qtm_port
        connection = await qtm_rt.connect("127.0.0.1", port, version="1.19")
        assert connection is not None
        xml = await connection.get_parameters(["6d"])
        every = await connection.get_parameters(["all"])
        got = []
        await connection.stream_frames(components=["6d"], on_packet=got.append)
        await elapse(0.3)
        connection.disconnect()
        return xml, every, got

    xml, every, got = serve(pinned, target_body="target")
    root = ET.fromstring(xml)
    assert root.tag == "QTM_Parameters_Ver_1.19"
    six = root.find("The_6D")
    # what Qualisys' C++ SDK reads below minor version 21: Bodies, then Name, RGBColor, Point X/Y/Z
    assert int(six.find("Bodies").text) == 2
    bodies = six.findall("Body")
    assert [b.find("Name").text for b in bodies] == ["khepera", "target"]
    assert all(b.find("RGBColor") is not None for b in bodies)
    points = [(float(p.find("X").text), float(p.find("Y").text), float(p.find("Z").text))
              for p in bodies[0].findall("Point")]
    assert points == list(KHEPERA_CAP_MM)
    assert [e.text for e in six.find("Euler")] == ["Roll", "Pitch", "Yaw"]
    assert [n.text for n in root.findall("*/Body/Name")] == ["khepera", "target"]
    assert {c.tag for c in ET.fromstring(every)} == {"General", "The_3D", "The_6D"}
    assert got and got[-1].get_6d()[0].body_count == 2


def test_capture_clock_runs_through_the_start_of_the_scenario(serve):  # noqa: F811

    async def across_start(server):
        port = server.qtm_port
        robot_port = server.robot_port
        connection = await qtm_rt.connect("127.0.0.1", port)
        got: list[tuple[float, object]] = []
        await connection.stream_frames(components=["6d"],
                                       on_packet=lambda p: got.append((server.clock.now(), p)))
        await elapse(1.5)
        robot = await RobotClient.connect("127.0.0.1", robot_port)
        await robot.set_speeds(300, 300)  # starts the scenario clock
        await elapse(1.5)
        await robot.close()
        connection.disconnect()
        return got

    got = serve(across_start)
    numbers = [p.framenumber for _, p in got]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
    assert {b.timestamp - a.timestamp for (_, a), (_, b) in itertools.pairwise(got)} == {10_000}
    gaps = [b - a for (a, _), (b, _) in itertools.pairwise(got)]
    odd = [g for g in gaps if abs(g - 0.01) > 1e-9]
    print("arrival gaps off the 10 ms grid:", odd)
    assert len(odd) <= 1 and all(0 < g < 0.01 + 0.02 for g in odd)
    xs = [p.get_6d()[1][0][0].x for _, p in got]
    assert 0.0 < max(xs[:100]) - min(xs[:100]) < 3.0 < max(xs) - min(xs)  # noisy rest, moving
