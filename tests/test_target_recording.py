"""A moving target in the recordings: run.rrd, run.mcap and the trajectory figure draw H(t).

The synthetic trace (``recording_fixtures``), its H columns filled as the loop fills them, is fed
to the real sinks with a RunInfo whose scenario moves the target; every expected position comes
from ``target_path`` of the same scenario, the path the plant and the QTM stand-in use.
"""

from __future__ import annotations

import dataclasses
import subprocess

import numpy as np
import pytest

from tests.recording_fixtures import (
    blocks,
    run_info,
    summary_for,
    synthetic_columns,
    synthetic_events,
)
from twin.recording.mcap_sink import McapSink
from twin.recording.readback import (
    iter_mcap_messages,
    read_rrd,
    read_run,
    rerun_executable,
    rrd_columns,
)
from twin.recording.rerun_sink import RerunSink
from twin.recording.target_track import run_target_path
from twin.trace.columns import RunInfo

DURATION_S = 10.0
VELOCITY = (0.05, -0.02)


def moving_info(duration_s: float = DURATION_S, motion: dict | None = None) -> RunInfo:
    """The synthetic run's info with a target moving at ``VELOCITY`` (or ``motion``)."""
    info = run_info(duration_s, "moving")
    target = {"x_m": 0.0, "y_m": 0.0, "motion": "constant_velocity",
              "velocity_mps": list(VELOCITY), **(motion or {})}
    return dataclasses.replace(info, scenario={**dict(info.scenario), "target": target})


def feed(sinks, info: RunInfo) -> dict[str, np.ndarray]:
    """The synthetic trace with H's columns filled from the scenario's path, as the loop fills
    them, through ``sinks``."""
    cols = synthetic_columns(info.duration_s)
    where = run_target_path(info).positions(cols["t_s"])
    cols["target_x_m"], cols["target_y_m"] = where[:, 0].copy(), where[:, 1].copy()
    events = synthetic_events(cols)
    for sink in sinks:
        sink.open(info)
    for block in blocks(cols, events):
        for sink in sinks:
            sink.write(block)
    for sink in sinks:
        sink.close(summary_for(cols, len(cols["t_ns"])))
    return cols


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("moving")
    info = moving_info()
    cols = feed([RerunSink(folder / "run.rrd", background=False),
                 McapSink(folder / "run.mcap", background=False)], info)
    return folder, cols, info


def test_the_path_is_the_scenarios():
    path = run_target_path(moving_info())
    assert path.moving
    assert path.position(4.0) == pytest.approx((4.0 * VELOCITY[0], 4.0 * VELOCITY[1]))
    still = run_target_path(run_info(DURATION_S))
    assert not still.moving and still.position(4.0) == (0.0, 0.0)


def test_rrd_moves_the_target_and_its_circles_every_tick(recorded):
    folder, cols, _ = recorded
    expected = np.column_stack([cols["t_s"] * VELOCITY[0], cols["t_s"] * VELOCITY[1]])
    for entity in ("/world/target", "/world/circles"):
        t, rows = rrd_columns(folder / "run.rrd", entity, "Transform3D:translation")
        assert np.array_equal(t, cols["t_ns"])
        got = np.array([row[0] for row in rows], dtype=float)
        assert np.allclose(got[:, :2], expected, atol=1e-6) and np.all(got[:, 2] == 0)


def test_rrd_draws_the_targets_trail_ending_at_h(recorded):
    folder, cols, _ = recorded
    t, strips = rrd_columns(folder / "run.rrd", "/world/target_trail", "LineStrips3D:strips")
    assert np.array_equal(t, cols["t_ns"])
    ends = np.array([row[0][-1][:2] for row in strips], dtype=float)
    starts = np.array([row[0][0][:2] for row in strips], dtype=float)
    assert np.allclose(ends, np.column_stack([cols["t_s"] * VELOCITY[0],
                                              cols["t_s"] * VELOCITY[1]]), atol=1e-6)
    assert np.allclose(starts[1:], ends[:-1])  # one continuous line, one segment per tick
    report = read_rrd(folder / "run.rrd")
    assert not report.truncated and report.summary is not None
    assert report.entities["/world/target_trail"].rows == len(cols["t_ns"])


def test_rrd_of_a_moving_target_verifies_and_both_files_read_back(recorded):
    done = subprocess.run([rerun_executable(), "rrd", "verify", str(recorded[0] / "run.rrd")],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    (recorded[0] / "summary.json").write_text('{"status": "ok"}', encoding="utf-8")
    report = read_run(recorded[0])
    assert report.problems == () and not report.mcap.truncated and not report.rrd.truncated


def test_a_still_target_has_no_target_rows(tmp_path):
    feed([RerunSink(tmp_path / "run.rrd", background=False),
          McapSink(tmp_path / "run.mcap", background=False)], run_info(4.0))
    report = read_rrd(tmp_path / "run.rrd")
    assert "/world/target_trail" not in report.entities
    t, _ = rrd_columns(tmp_path / "run.rrd", "/world/target", "Transform3D:translation")
    assert t.size == 0
    frames = {tf.child_frame_id for topic, _, message in
              iter_mcap_messages(tmp_path / "run.mcap", ("/tf",)) for tf in message.transforms}
    assert frames == {"robot"}
    topics = {topic for topic, _, _ in iter_mcap_messages(tmp_path / "run.mcap")}
    assert "/scene/target_trail" not in topics


def test_mcap_has_the_target_frame_moving_and_the_arena_locked_to_it(recorded):
    folder, cols, _ = recorded
    poses = {}
    for _, log_ns, message in iter_mcap_messages(folder / "run.mcap", ("/tf",)):
        for tf in message.transforms:
            if tf.child_frame_id == "target":
                assert tf.parent_frame_id == "world"
                poses[log_ns] = (tf.translation.x, tf.translation.y)
    assert sorted(poses) == cols["t_ns"].tolist()
    got = np.array([poses[t] for t in cols["t_ns"].tolist()])
    assert np.allclose(got, np.column_stack([cols["t_s"] * VELOCITY[0],
                                             cols["t_s"] * VELOCITY[1]]), atol=1e-9)
    arena = [m for _, _, m in iter_mcap_messages(folder / "run.mcap", ("/scene/arena",))]
    entity = arena[0].entities[0]
    assert entity.frame_id == "target" and entity.frame_locked
    assert entity.spheres[0].pose.position.x == 0.0
    clouds = [m for _, _, m in iter_mcap_messages(folder / "run.mcap", ("/points/arena",))]
    assert clouds[0].frame_id == "target"
    trail = [m for _, _, m in iter_mcap_messages(folder / "run.mcap", ("/scene/target_trail",))]
    last = trail[-1].entities[0].lines[0].points[-1]
    assert (last.x, last.y) == pytest.approx(tuple(got[-1]))


def test_the_trajectory_figure_draws_hs_path(tmp_path):
    from twin.recording.plots import plot_trajectory
    from twin.recording.plots_geometry import RunGeometry

    info = moving_info()
    cols = synthetic_columns(DURATION_S)
    geometry = RunGeometry.from_scenario({**dict(info.scenario), "seed": info.seed})
    assert geometry.target_path is not None
    fig = plot_trajectory(cols, geometry, {})
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    xs, ys = lines["target path H(t)"].get_data()
    assert xs[-1] == pytest.approx(cols["t_s"][-1] * VELOCITY[0])
    assert ys[-1] == pytest.approx(cols["t_s"][-1] * VELOCITY[1])
    still = RunGeometry.from_scenario(dict(run_info(DURATION_S).scenario))
    assert still.target_path is None
    labels = [line.get_label() for line in plot_trajectory(cols, still, {}).axes[0].get_lines()]
    assert "target H" in labels and "target path H(t)" not in labels


def test_a_moving_target_run_without_rows_still_closes_both_files(tmp_path):
    info = moving_info()
    for sink in (RerunSink(tmp_path / "run.rrd", background=False),
                 McapSink(tmp_path / "run.mcap", background=False)):
        sink.open(info)
        sink.close({"status": "error"})
    report = read_rrd(tmp_path / "run.rrd")
    assert not report.truncated and report.summary == {"status": "error"}
    assert [t for t, _, _ in iter_mcap_messages(tmp_path / "run.mcap", ("/tf",))] == []
