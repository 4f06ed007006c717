"""The target as QTM sees it: its own 6D body in the stand-in, read by the lab runner by name.

Real sockets on 127.0.0.1, the stock ``qtm_rt`` client, virtual time (``VirtualClock``):
``twin serve`` with a still target streamed as the body "target", and a moving target's body
through the stand-in's encoder (``target_body``) behind the real QTM server. (A wall-clock
``twin dryrun`` with a moving target passed by hand: see docs/moving-target.md.)
"""

from __future__ import annotations

import asyncio
import csv
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import qtm_rt

from tests.serve_support import start_serve, stream_6d
from tests.virtual_qtm import OFF_GRID_S, RATE_HZ
from twin.clock import VirtualClock, elapse
from twin.errors import LabError, ScenarioError
from twin.lab.frames import body_index
from twin.lab.runner_config import RunnerConfig
from twin.paths import DEFAULT_SCENARIO, SCENARIOS_DIR
from twin.qtm import protocol as qp
from twin.qtm.pose_noise import NOISE_STREAM, TARGET_NOISE_STREAM, PoseNoise, target_body
from twin.qtm.server import QtmServer, QtmServerConfig
from twin.scenario import load_scenario
from twin.scenario.target_motion import constant_velocity_path, still_path
from twin.standin.dryrun import DryRunOptions, run_dryrun, with_target_body

COMPONENTS = ["6d", "6dres", "6deuler", "6deulerres"]
PATH = constant_velocity_path(0.2, -0.1, 0.08, 0.03, 30.0)
NOISE = PoseNoise(position_m=0.0003, seed=5, stream=TARGET_NOISE_STREAM)


def names_of(xml_text: bytes) -> list[str]:
    return [(n.text or "").strip() for n in ET.fromstring(xml_text).findall("*/Body/Name")]


def test_a_moving_targets_body_is_at_h_of_its_capture_time_with_its_own_noise():
    errors = []
    for n in range(1, 400):
        t_ns = n * 10_000_000
        body = target_body(PATH, NOISE, t_ns, n)
        hx, hy = PATH.position(t_ns / 1e9)
        errors.append((body.position_mm[0] - 1000 * hx, body.position_mm[1] - 1000 * hy))
    errors = np.array(errors)
    assert np.all(np.abs(errors) < 5 * 0.3)  # 5 sigma of 0.3 mm
    assert 0.2 < errors.std() < 0.4  # the noise is there, at its size [mm]
    robot = PoseNoise(position_m=0.0003, seed=5, stream=NOISE_STREAM)
    same_frame = target_body(PATH, robot, 10_000_000, 1).position_mm
    assert same_frame != target_body(PATH, NOISE, 10_000_000, 1).position_mm  # own stream
    assert target_body(PATH, NOISE, 10_000_000, 1) == target_body(PATH, NOISE, 10_000_000, 1)
    still = target_body(still_path(0.5, 0.25), NOISE, 10_000_000, 1)
    assert still.position_mm == (500.0, 250.0, 0.0)


def test_the_stock_client_reads_a_moving_target_in_every_6d_component():
    clock = VirtualClock()

    async def main():
        server = QtmServer(QtmServerConfig(port=0, body_names=("khepera", "target"),
                                           frequency_hz=RATE_HZ), clock=clock)
        await server.start()

        async def produce():
            n = 0
            while True:
                n += 1
                t_ns = (n - 1) * 10_000_000
                robot = qp.pose_to_body6d(1.0, 0.0, 0.058, 0.0)
                server.publish(qp.QtmFrame(t_ns // 1000, n,
                                           (robot, target_body(PATH, NOISE, t_ns, n))))
                await clock.sleep_until(n / RATE_HZ)

        task = asyncio.get_running_loop().create_task(produce())
        try:
            await elapse(OFF_GRID_S)
            connection = await qtm_rt.connect("127.0.0.1", server.port)
            xml = await connection.get_parameters(["6d"])
            got = []
            await connection.stream_frames(components=COMPONENTS, on_packet=got.append)
            await elapse(1.0)
            await connection.stream_frames_stop()
            connection.disconnect()
            return xml, got
        finally:
            task.cancel()
            await server.close()

    xml, got = clock.run(main())
    assert names_of(xml) == ["khepera", "target"]
    index = body_index(xml, "target")
    assert index == 1 and len(got) >= 90
    for packet in got:
        hx, hy = PATH.position(packet.timestamp / 1e6)
        for getter in (packet.get_6d, packet.get_6d_residual, packet.get_6d_euler,
                       packet.get_6d_euler_residual):
            header, bodies = getter()
            assert header.body_count == 2
            assert bodies[0][0].x == pytest.approx(1000.0)  # the robot stays body 0
            position = bodies[index][0]
            assert position.x == pytest.approx(1000 * hx, abs=2.0)
            assert position.y == pytest.approx(1000 * hy, abs=2.0)
        (_, _, residual) = packet.get_6d_residual()[1][index]
        assert math.isfinite(residual.residual)


def test_twin_serve_streams_a_named_target_body_at_h():
    clock = VirtualClock()
    scenario = load_scenario(DEFAULT_SCENARIO, ["duration_s=5"])

    async def main():
        server, playing = await start_serve(scenario, clock, target_body="post")
        try:
            return await stream_6d(server.qtm_port, COMPONENTS, 0.3 + OFF_GRID_S)
        finally:
            playing.cancel()
            await server.close()

    xml, got = clock.run(main())
    assert names_of(xml) == ["khepera", "post"]
    h = (1000 * scenario.target.x_m, 1000 * scenario.target.y_m)
    assert got
    for packet in got:
        for getter in (packet.get_6d, packet.get_6d_euler, packet.get_6d_euler_residual):
            _, bodies = getter()
            assert (bodies[1][0].x, bodies[1][0].y) == h


def test_a_moving_target_is_named_for_the_dry_run_and_a_still_one_is_not():
    still = load_scenario(DEFAULT_SCENARIO)
    moving = load_scenario(DEFAULT_SCENARIO, {"target.motion": "constant_velocity",
                                              "target.velocity_mps": [0.05, 0.0]})
    options = DryRunOptions(str(DEFAULT_SCENARIO), ())
    assert with_target_body(options, still).target_body is None
    assert with_target_body(options, moving).target_body == "target"
    named = DryRunOptions(str(DEFAULT_SCENARIO), (), target_body="post")
    assert with_target_body(named, moving).target_body == "post"


def test_lab_target_body_is_checked_and_found_by_name():
    with pytest.raises(ScenarioError, match="lab.target_body"):
        RunnerConfig(target_body="khepera")
    with pytest.raises(ScenarioError, match="lab.target_body"):
        RunnerConfig(target_body=" ")
    xml = ("<QTM_Parameters_Ver_1.25><The_6D><Body><Name>khepera</Name></Body><Body><Name>"
           "target</Name></Body></The_6D></QTM_Parameters_Ver_1.25>")
    assert body_index(xml, "target") == 1
    with pytest.raises(LabError, match="'post'"):
        body_index(xml, "post")


def read_csv(path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def test_the_dry_run_lab_frames_carry_the_target_body_and_the_log_records_it(tmp_path,
                                                                             monkeypatch):
    """A still target, tracked as a body: every frame the controller gets carries H, and
    target_frames.csv records it beside frames.csv, frame for frame."""
    from twin.controller import CircumnavigationController

    seen = []
    tick = CircumnavigationController.tick

    def spy(self, now_ns, frame):
        if frame is not None:
            seen.append((frame.target_x_m, frame.target_y_m))
        return tick(self, now_ns, frame)

    monkeypatch.setattr(CircumnavigationController, "tick", spy)
    multi = SCENARIOS_DIR / "paper_multi_entry.toml"
    overrides = ("duration_s=3",)
    scenario = load_scenario(multi, list(overrides))
    options = DryRunOptions(str(multi), overrides, record=False, schedule="scenario",
                            target_body="target")
    lab, report = run_dryrun(scenario, options, tmp_path / "dry", clock=VirtualClock())
    assert lab["status"] == "ok"
    h = (scenario.target.x_m, scenario.target.y_m)
    assert len(seen) > 100 and set(seen) == {h}
    targets = read_csv(tmp_path / "dry" / "target_frames.csv")
    frames = read_csv(tmp_path / "dry" / "frames.csv")
    assert [r["frame_number"] for r in targets] == [r["frame_number"] for r in frames]
    assert all((float(r["x_m"]), float(r["y_m"]), r["valid"]) == (*h, "1") for r in targets)
    assert report["pass"], report["checks"]


def test_an_untracked_target_writes_no_target_log(tmp_path):
    multi = SCENARIOS_DIR / "paper_multi_entry.toml"
    overrides = ("duration_s=1",)
    options = DryRunOptions(str(multi), overrides, record=False, schedule="scenario")
    run_dryrun(load_scenario(multi, list(overrides)), options, tmp_path / "dry",
               clock=VirtualClock())
    assert (tmp_path / "dry" / "frames.csv").is_file()
    assert not (tmp_path / "dry" / "target_frames.csv").exists()
