"""McapSink: run.mcap read back with the mcap reader and protobuf decoders from its own schemas."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from rerun.chunk import RrdReader

from tests.recording_fixtures import (
    blocks,
    drive,
    law_run_info,
    run_info,
    synthetic_columns,
)
from twin.recording import BlockOutlet, BlockWorker
from twin.recording.mcap_sink import (
    METRICS_FIELDS,
    McapSink,
    Metrics,
    encode_metrics,
)
from twin.recording.readback import mcap_metrics, read_rrd, rerun_executable
from twin.trace.columns import EVENT_KINDS

FOXGLOVE_SCHEMAS = {"foxglove.FrameTransforms", "foxglove.SceneUpdate", "foxglove.Log"}


@pytest.fixture(scope="module", params=[True, False], ids=["background", "inline"])
def run(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    cols, events, summary = drive([McapSink(path, background=request.param)], duration_s=20.0)
    return path, cols, events, summary


def decoded(path, topic):
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, m.publish_time, d)
                for _s, _c, m, d in reader.iter_decoded_messages(topics=[topic])]


def test_lists_foxglove_schemas_by_exact_name(run):
    with run[0].open("rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: s.encoding for s in summary.schemas.values()}
    assert set(schemas) >= FOXGLOVE_SCHEMAS
    assert "khepera_twin.Metrics" in schemas
    assert set(schemas.values()) == {"protobuf"}
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert topics["/tf"] == "foxglove.FrameTransforms"
    assert topics["/events"] == "foxglove.Log"
    assert topics["/scene/arena"] == "foxglove.SceneUpdate"


def test_metrics_equal_the_trace_row_by_row(run):
    path, cols, _, _ = run
    messages = decoded(path, "/metrics")
    assert len(messages) == len(cols["t_ns"])
    log_times = np.array([t for t, _, _ in messages])
    np.testing.assert_array_equal(log_times, cols["t_ns"])
    for name, _dtype in METRICS_FIELDS[:-1]:
        values = np.array([getattr(m, name) for _, _, m in messages])
        np.testing.assert_array_equal(values, cols[name], err_msg=name)
    margin = np.array([m.barrier_margin for _, _, m in messages])
    np.testing.assert_allclose(margin, 0.25 - cols["eta"] ** 2)


def test_frame_transforms_follow_the_true_pose(run):
    path, cols, _, _ = run
    messages = decoded(path, "/tf")
    assert len(messages) == len(cols["t_ns"])  # one message per trace row
    assert all(len(m.transforms) == 1 for _, _, m in messages)
    transforms = [m.transforms[0] for _, _, m in messages]
    log_times = np.array([t for t, _, _ in messages])
    np.testing.assert_array_equal(log_times, cols["t_ns"])  # each logged at its own tick
    assert len(np.unique(log_times)) == len(log_times)
    stamps = np.array([tf.timestamp.seconds * 10**9 + tf.timestamp.nanos for tf in transforms])
    np.testing.assert_array_equal(stamps, cols["t_ns"])
    np.testing.assert_array_equal([tf.translation.x for tf in transforms], cols["x_m"])
    np.testing.assert_array_equal([tf.translation.y for tf in transforms], cols["y_m"])
    yaw = np.array([2 * math.atan2(tf.rotation.z, tf.rotation.w) for tf in transforms])
    np.testing.assert_allclose(np.cos(yaw), np.cos(cols["heading_rad"]), atol=1e-12)
    np.testing.assert_allclose(np.sin(yaw), np.sin(cols["heading_rad"]), atol=1e-12)
    assert {(tf.parent_frame_id, tf.child_frame_id) for tf in transforms} == {("world", "robot")}


def test_events_are_logs_at_their_simulation_times(run):
    path, _, events, _ = run
    logs = decoded(path, "/events")
    assert [(t, m.name) for t, _, m in logs] == [(e.t_ns, e.kind) for e in events]
    assert [m.message for _, _, m in logs] == [f"{e.kind}: {e.message}" for e in events]
    assert all(m.timestamp.seconds * 10**9 + m.timestamp.nanos == t for t, _, m in logs)
    assert all(m.level == 2 for _, _, m in logs)  # INFO


def test_scene_has_target_three_circles_and_a_trail(run):
    path, cols, _, _ = run
    (_, _, arena), = decoded(path, "/scene/arena")
    entity = arena.entities[0]
    assert entity.frame_id == "world" and len(entity.spheres) == 1
    radii = sorted(round(math.hypot(c.points[0].x, c.points[0].y), 6) for c in entity.lines)
    assert radii == [0.4, 0.7, 1.0]
    (_, _, robot), = decoded(path, "/scene/robot")
    assert robot.entities[0].frame_id == "robot" and robot.entities[0].frame_locked
    trail = decoded(path, "/scene/trail")
    ids = [u.entities[0].id for _, _, u in trail]
    assert len(set(ids)) == len(ids) == 40  # one new entity per 0.5 s block
    points = sum(len(u.entities[0].lines[0].points) for _, _, u in trail)
    assert points == len(cols["t_ns"]) + len(trail) - 1


def test_each_block_is_its_own_chunk_of_under_a_second(run):
    with run[0].open("rb") as f:
        summary = make_reader(f).get_summary()
    spans = [c.message_end_time - c.message_start_time for c in summary.chunk_indexes]
    assert len(spans) >= 40
    assert max(spans) < 10**9


def test_metadata_holds_run_info_and_summary(run):
    path, _, _, summary = run
    with path.open("rb") as f:
        metadata = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert json.loads(metadata["run_info"]["json"])["geometry"]["safety_m"] == 0.4
    assert json.loads(metadata["summary"]["json"]) == summary
    assert metadata["summary"]["status"] == "ok"


def test_vectorised_metrics_decode_like_the_protobuf_api():
    cols = synthetic_columns(1.0)
    cols["saturated"][3] = True
    cols["range_meas_m"][4] = math.nan
    raw = encode_metrics(cols, delta=0.5)
    for i in (0, 3, 4, len(raw) - 1):
        expected = Metrics(**{name: cols[name][i].item() for name, _ in METRICS_FIELDS[:-1]},
                           barrier_margin=0.25 - cols["eta"][i] ** 2)
        got = Metrics.FromString(raw[i])
        for name, _ in METRICS_FIELDS:
            a, b = getattr(got, name), getattr(expected, name)
            assert a == b or (math.isnan(a) and math.isnan(b)), name


def test_rerun_converts_the_foxglove_messages(run, tmp_path):
    path, cols, _, _ = run
    out = tmp_path / "converted.rrd"
    done = subprocess.run([rerun_executable(), "mcap", "convert", str(path), "-o", str(out)],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr[-500:]
    report = read_rrd(out)
    entities = report.entities
    assert entities["/tf"].rows == len(cols["t_ns"])
    assert entities["/events"].rows >= 2
    assert entities["/points/arena"].rows == entities["/points/robot"].rows == 1
    reader = RrdReader(out)
    times = set()
    for chunk in reader.stream().filter(content="/tf", has_timeline="message_log_time").to_chunks():
        times.update(chunk.to_record_batch().column("message_log_time").cast("int64").to_pylist())
    assert len(times) == len(cols["t_ns"])  # one time per pose: nothing shown ahead of its tick
    texts = []
    for chunk in reader.stream().filter(content="/events").to_chunks():
        batch = chunk.to_record_batch()
        if "TextLog:text" in batch.schema.names:
            texts += [v[0] if isinstance(v, list) else v
                      for v in batch.column("TextLog:text").to_pylist()]
    assert texts and all(t.split(": ")[0] in EVENT_KINDS for t in texts)  # kinds kept


def test_rerun_gets_the_arena_as_points(run, tmp_path):
    path = run[0]
    ((_, _, cloud),) = decoded(path, "/points/arena")
    assert cloud.frame_id == "world" and cloud.point_stride == 16
    xyz = np.frombuffer(cloud.data, dtype=[("p", "<f4", 3), ("c", "u1", 4)])["p"]
    radii = np.round(np.hypot(xyz[:, 0], xyz[:, 1]).astype(float), 3)
    assert set(radii.tolist()) == {0.0, 0.4, 0.7, 1.0}
    ((_, _, robot),) = decoded(path, "/points/robot")
    assert robot.frame_id == "robot"


def test_law_columns_are_fields_of_the_metrics_channel(tmp_path):
    path = tmp_path / "law.mcap"
    info = law_run_info(2.0, ("sigma",))
    cols = synthetic_columns(2.0)
    cols["law_sigma"] = np.linspace(-1.0, 1.0, len(cols["t_ns"]))
    sink = McapSink(path, background=False)
    sink.open(info)
    for block in blocks(cols, []):
        sink.write(block)
    sink.close({"status": "ok"})
    metrics = mcap_metrics(path)
    np.testing.assert_array_equal(metrics["law_sigma"], cols["law_sigma"])
    np.testing.assert_array_equal(metrics["range_m"], cols["range_m"])


def test_block_worker_keeps_order_and_one_block_in_flight():
    done, in_flight = [], []

    def handle(item):
        in_flight.append(item)
        assert len(in_flight) - len(done) == 1
        done.append(item)

    worker = BlockWorker(handle, "test")
    for i in range(50):
        worker.submit(i)
        assert len(done) >= i  # everything before the block just handed over is written
    worker.finish()
    assert done == list(range(50))


def test_block_worker_raises_the_writers_error_in_the_callers_thread():
    def handle(item):
        if item == 2:
            raise OSError(28, "No space left on device")

    worker = BlockWorker(handle, "test")
    worker.submit(1)
    worker.submit(2)
    with pytest.raises(OSError, match="No space left"):
        worker.submit(3)
    worker.finish()


def test_a_failed_last_block_still_leaves_a_finished_file(tmp_path):
    path = tmp_path / "run.mcap"
    sink = McapSink(path)
    cols = synthetic_columns(2.0)
    sink.open(run_info(2.0))
    for block in blocks(cols, [])[:-1]:
        sink.write(block)

    def broken(block):
        raise OSError(5, "Input/output error")

    sink._outlet.finish()
    sink._outlet = BlockOutlet(broken, True, "test")  # the disk fails under the last block
    sink.write(blocks(cols, [])[-1])
    with pytest.raises(OSError, match="Input/output"):
        sink.close({"status": "ok"})
    with path.open("rb") as f:
        assert make_reader(f).get_summary() is not None
