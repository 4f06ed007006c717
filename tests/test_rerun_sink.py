"""RerunSink: run.rrd read back with rerun's own chunk reader and checked against the trace."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from rerun.chunk import RrdReader

from tests.polling import poll_until
from tests.recording_fixtures import blocks, drive, run_info, synthetic_columns
from twin.recording.readback import (
    EntityInfo,
    read_rrd,
    rerun_executable,
    rrd_columns,
    rrd_series,
)
from twin.recording.rerun_blueprint import view_title
from twin.recording.rerun_sink import PANELS, RerunSink, heading_quaternions


@pytest.fixture(scope="module", params=[True, False], ids=["background", "inline"])
def run(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    cols, events, summary = drive([RerunSink(path, background=request.param)], duration_s=20.0)
    return path, cols, events, summary


def test_rrd_verify_passes(run):
    path = run[0]
    done = subprocess.run([rerun_executable(), "rrd", "verify", str(path)],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr


def test_every_series_has_one_row_per_trace_row(run):
    path, cols, _, _ = run
    n = len(cols["t_ns"])
    report = read_rrd(path)
    for panel in PANELS:
        assert report.entities[f"/{panel.entity}"].rows == n, panel.entity
    assert report.entities["/world/robot"].rows == n
    assert not report.truncated and report.has_blueprint


def test_times_are_the_trace_nanoseconds(run):
    path, cols, _, _ = run
    t, _ = rrd_series(path, "/plots/range")
    np.testing.assert_array_equal(t, cols["t_ns"])


def test_scalar_values_equal_the_trace(run):
    path, cols, _, _ = run
    _, rng = rrd_series(path, "/plots/range")
    np.testing.assert_array_equal(rng[:, 1], cols["range_m"])  # true over measured
    np.testing.assert_array_equal(np.isnan(rng[:, 0]), np.isnan(cols["range_meas_m"]))
    np.testing.assert_allclose(rng[:, 2:], np.tile([1.0, 0.7, 0.4], (len(rng), 1)))
    _, wheels = rrd_series(path, "/plots/wheels")
    np.testing.assert_array_equal(wheels[:, 0], cols["wheel_left_cmd_mps"])
    np.testing.assert_array_equal(wheels[:, 3], cols["wheel_right_mps"])
    _, margin = rrd_series(path, "/plots/barrier_margin")
    np.testing.assert_allclose(margin[:, 0], 0.5**2 - cols["eta"] ** 2)
    _, bearing = rrd_series(path, "/plots/bearing")
    np.testing.assert_array_equal(bearing[:, 0], cols["bearing_rad"])
    assert np.all(bearing[:, 1] == pytest.approx(math.pi / 2))


def test_robot_pose_equals_the_trace_to_float32(run):
    path, cols, _, _ = run
    _, translation = rrd_columns(path, "/world/robot", "Transform3D:translation")
    _, quaternion = rrd_columns(path, "/world/robot", "Transform3D:quaternion")
    xyz = np.array([row[0] for row in translation])
    np.testing.assert_array_equal(xyz[:, 0], cols["x_m"].astype(np.float32))
    np.testing.assert_array_equal(xyz[:, 1], cols["y_m"].astype(np.float32))
    q = np.array([row[0] for row in quaternion])
    expected = heading_quaternions(cols["heading_rad"]).astype(np.float32)
    np.testing.assert_array_equal(q, expected)


def test_events_carry_their_times_and_levels(run):
    path, _, events, _ = run
    recorded = read_rrd(path).events
    assert [(e.t_ns, e.kind) for e in recorded] == [(e.t_ns, e.kind) for e in events]
    assert {e.level for e in recorded} == {"INFO"}
    assert len(events) >= 2


def test_summary_and_run_info_are_stored(run):
    path, _, _, summary = run
    report = read_rrd(path)
    assert report.summary["status"] == summary["status"] == "ok"
    assert report.info["geometry"]["desired_m"] == 1.0


def test_trail_is_one_two_point_segment_per_tick(run):
    """Each tick adds the segment from the previous position to its own: no growing path."""
    path, cols, _, _ = run
    t, strips = rrd_columns(path, "/world/trail", "LineStrips3D:strips")
    np.testing.assert_array_equal(t, cols["t_ns"])
    assert all(len(row) == 1 and len(row[0]) == 2 for row in strips)
    ends = np.array([row[0][1][:2] for row in strips])
    starts = np.array([row[0][0][:2] for row in strips])
    np.testing.assert_array_equal(starts[1:], ends[:-1])  # joined, no gap


def test_newest_trail_point_is_the_robot_at_every_tick(run):
    """The trail ends at the robot at every cursor position: at each tick time the newest
    trail point read back from run.rrd is within 1 cm of the robot's logged translation."""
    path, cols, _, _ = run
    t_trail, strips = rrd_columns(path, "/world/trail", "LineStrips3D:strips")
    t_robot, translation = rrd_columns(path, "/world/robot", "Transform3D:translation")
    robot = np.array([row[0][:2] for row in translation])
    newest = np.array([row[0][-1][:2] for row in strips])
    for t in cols["t_ns"]:  # latest-at, as the viewer queries at a cursor on a tick
        i, j = np.searchsorted(t_trail, t, "right") - 1, np.searchsorted(t_robot, t, "right") - 1
        assert i >= 0 and j >= 0, t
        assert np.hypot(*(newest[i] - robot[j])) < 0.01, t
    assert len(t_trail) == len(cols["t_ns"])


def test_rrd_size_grows_linearly_with_run_length(tmp_path):
    sizes = {}
    for duration in (20.0, 40.0, 80.0):
        path = tmp_path / f"run{duration:.0f}.rrd"
        drive([RerunSink(path)], duration_s=duration)
        sizes[duration] = path.stat().st_size
    first, second = sizes[40.0] - sizes[20.0], sizes[80.0] - sizes[40.0]
    assert second == pytest.approx(2 * first, rel=0.2), sizes


def test_blueprint_holds_the_top_view_the_panels_and_the_log(run):
    reader = RrdReader(run[0])
    views = []
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            kind = batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
            name = batch.column("ViewBlueprint:display_name").to_pylist()[0][0]
            views.append((kind, name))
    assert ("3D", "Arena (top view)") in views
    assert ("TextLog", "All events") in views and ("TextDocument", "Events so far") in views
    titles = sorted(view_title(p, run_info(20.0)) for p in PANELS)
    assert sorted(n for k, n in views if k == "TimeSeries") == titles


def test_error_close_still_writes_a_complete_file(tmp_path):
    path = tmp_path / "run.rrd"
    cols, events, _ = drive([RerunSink(path)], duration_s=20.0, fail_at_s=7.3)
    report = read_rrd(path)
    assert not report.truncated
    assert report.summary["status"] == "error"
    assert report.events[-1].kind == "error" and report.events[-1].level == "ERROR"
    assert report.events[-1].t_ns == events[-1].t_ns
    assert report.entities["/plots/range"].rows == len(cols["t_ns"])


def test_close_twice_and_unopened_close_are_harmless(tmp_path):
    sink = RerunSink(tmp_path / "never.rrd")
    sink.close(None)
    assert not (tmp_path / "never.rrd").exists()
    path = tmp_path / "twice.rrd"
    sink = RerunSink(path)
    drive([sink], duration_s=2.0)
    sink.close({"status": "ok"})
    assert read_rrd(path).summary["status"] == "ok"


def test_every_block_is_sent_when_flush_every_is_zero(tmp_path):
    path = tmp_path / "eager.rrd"
    drive([RerunSink(path, flush_every_s=0.0)], duration_s=5.0)
    report = read_rrd(path)
    assert report.entities["/world/trail"].rows == report.entities["/world/robot"].rows == 250
    assert report.entities["/world/trail"].chunks == 1 + 10  # the style, then one per block


def test_a_slow_run_writes_every_block_through(tmp_path):
    """With the wall-time bound at 0 (a real-time run), each block reaches the file unclosed."""
    path = tmp_path / "live.rrd"
    sink = RerunSink(path, flush_every_s=100.0, flush_every_wall_s=0.0)
    cols = synthetic_columns(3.0)
    sink.open(run_info(3.0))
    written = 0
    for block in blocks(cols, []):
        sink.write(block)
        written = block.stop
        poll_until(lambda rows=written: read_rrd(path).entities.get(
            "/plots/range", EntityInfo("")).rows >= rows, 10.0,
            f"the block ending at row {written} on disk", every_s=0.02)
    assert read_rrd(path).truncated  # still open: no footer yet
    sink.close({"status": "ok"})
    assert not read_rrd(path).truncated
