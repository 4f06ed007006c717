"""``twin serve`` driven by the stock ``qtm_rt`` client and the robot client: once as a real
process on the wall clock (the smoke test of the real command), once in virtual time.

The scenario is the paper's, 5 s long, with a MoCap blackout from 1.5 s to 2.0 s. The client's
decoded positions are compared with the ground truth ``twin serve`` writes (the true pose at
each frame's capture instant).
"""

from __future__ import annotations

import asyncio
import csv
import math
import re
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import qtm_rt

from tests.test_qtm_sdk_examples import serve  # noqa: F401  (the fixture)
from twin.clock import elapse
from twin.lab.robot_client import RobotClient

READY = re.compile(r"ready qtm=\S+:(\d+) robot=\S+:(\d+)")
NOISE_M = 0.0003  # the scenario default position noise [m]
BLACKOUT = (1.5, 2.0)


def start_serve(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, int, int]:
    argv = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())",
            "serve", "--set", "duration_s=5",
            "--set", f"mocap.blackouts_s=[[{BLACKOUT[0]}, {BLACKOUT[1]}]]",
            "--qtm-port", "0", "--robot-port", "0", "--linger-s", "0.5", "--quiet",
            "--truth", str(tmp_path / "truth.csv"), *extra]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    match = READY.search(line)
    assert match, f"no ready line from twin serve: {line!r}"
    return process, int(match[1]), int(match[2])


def read_truth(path: Path) -> list[dict[str, float]]:
    with path.open() as handle:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]


async def client_session(qtm_port: int, robot_port: int):
    connection = await qtm_rt.connect("127.0.0.1", qtm_port)
    assert connection is not None
    names = [n.text for n in ET.fromstring(await connection.get_parameters(["6d"]))
             .findall("*/Body/Name")]
    got: list[tuple[float, object]] = []
    await connection.stream_frames(frames="allframes", components=["6d"],
                                   on_packet=lambda p: got.append((time.monotonic(), p)))
    await elapse(3.0)
    await connection.stream_frames_stop()
    n_at_stop = len(got)
    await elapse(0.3)
    after_stop = len(got) - n_at_stop
    connection.disconnect()

    robot = await RobotClient.connect("127.0.0.1", robot_port)
    await robot.set_speeds(300, 300)
    await elapse(0.3)
    speeds = await robot.read_speeds()
    await robot.close()
    return names, got, after_stop, speeds


def test_stock_client_streams_the_twin(tmp_path):
    process, qtm_port, robot_port = start_serve(tmp_path, "--start", "now",
                                                "--target-body", "target")
    try:
        names, got, after_stop, speeds = asyncio.run(client_session(qtm_port, robot_port))
    finally:
        code = process.wait(timeout=20)
    assert code == 0
    assert names == ["khepera", "target"]
    assert after_stop <= 1

    times = [t for t, _ in got]
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert rate == pytest.approx(100.0, rel=0.2)  # generous: a wall-clock smoke on any load

    # robot commands reach the Plant through its link model: the wheels follow D,300,300
    assert speeds[0] == pytest.approx(300, abs=15) and speeds[1] == pytest.approx(300, abs=15)

    truth = read_truth(tmp_path / "truth.csv")
    errors, nan_frames, blackout_frames = [], 0, 0
    for _, packet in got:
        header, bodies = packet.get_6d()
        assert header.body_count == 2
        n = packet.framenumber - 1  # start=now: published number = frame index + 1
        row = truth[n]
        (position, rotation), (target_pos, _) = bodies
        assert (target_pos.x, target_pos.y) == (0.0, 0.0)
        in_blackout = BLACKOUT[0] <= row["t_s"] < BLACKOUT[1]
        blackout_frames += in_blackout
        if math.isnan(position.x):
            nan_frames += 1
            assert in_blackout and math.isnan(rotation.matrix[0])
            continue
        assert not in_blackout
        errors.append(math.hypot(position.x / 1000 - row["x_m"], position.y / 1000 - row["y_m"]))
        yaw = math.atan2(rotation.matrix[1], rotation.matrix[0])
        assert abs(math.remainder(yaw - row["yaw_rad"], 2 * math.pi)) < math.radians(0.6)
        assert position.z == pytest.approx(58.0, abs=2.0)  # mocap.z_noise_m = 0.3 mm
    assert nan_frames == blackout_frames >= 45  # the 0.5 s blackout, every frame NaN
    rms = math.sqrt(sum(e * e for e in errors) / len(errors))
    assert 0.5 * NOISE_M < rms / math.sqrt(2) < 1.5 * NOISE_M  # the noise, and only the noise
    assert max(errors) < 6 * NOISE_M


def test_serve_waits_for_the_first_command_and_streams_the_robot_at_rest(serve):  # noqa: F811
    """In this process, in virtual time: frames of the robot at rest until the first non-zero
    wheel command (a stop does not count), then the scenario clock runs."""

    async def session(server):
        connection = await qtm_rt.connect("127.0.0.1", server.qtm_port)
        got = []
        await connection.stream_frames(components=["6d"], on_packet=got.append)
        await elapse(0.5)
        before = [p.get_6d()[1][0][0] for p in got]
        robot = await RobotClient.connect("127.0.0.1", server.robot_port)
        await robot.stop()  # a stop does not start the clock
        await elapse(0.2)
        started_after_stop = server.wall_elapsed_s()
        n_idle = len(got)
        await robot.set_speeds(400, 400)  # this does
        await elapse(0.5)
        moving = [p.get_6d()[1][0][0] for p in got[n_idle:]]
        await robot.close()
        connection.disconnect()
        return before, started_after_stop, moving

    before, started_after_stop, moving = serve(session)
    assert len(before) == 50 and started_after_stop == 0.0
    spread = max(math.hypot(p.x - before[0].x, p.y - before[0].y) for p in before)
    assert 0.0 < spread < 4.0  # at rest [mm], with the MoCap noise (0.3 mm) from the first frame
    assert before[0].x == pytest.approx(1000.0, abs=1.0)  # the scenario's start (1.0, 0.8) m
    assert before[0].y == pytest.approx(800.0, abs=1.0)
    travelled = math.hypot(moving[-1].x - moving[0].x, moving[-1].y - moving[0].y) / 1000
    assert travelled > 0.1  # the clock runs: about 0.5 s at 0.3-0.6 m/s


def test_serve_with_the_c_robot_server_on_a_port_in_use_is_one_line_exit_2(c_robot_server):
    """Issue 27, 18: it exited 1; a port in use is refused before either server starts (the C
    server's own bind failure would be the same mistake): one line naming the option, exit 2."""
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        done = subprocess.run([sys.executable, "-c", "import sys; from twin.cli import main; "
                               "sys.exit(main())", "serve", "--robot-server", "c",
                               "--robot-port", str(port), "--qtm-port", "0", "--quiet"],
                              capture_output=True, text=True, timeout=60)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0] == (f"twin: error: --robot-port = '127.0.0.1:{port}': cannot listen there: "
                        "Address already in use")
