"""What the rerun viewer shows of run.rrd: labels apart, colours readable on both themes, every
time series over the whole run, the law's own columns in the diagnostics (read from the file)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from rerun.chunk import RrdReader

from tests.recording_fixtures import blocks, drive, law_run_info, run_info, synthetic_columns
from twin.recording import (
    ARENA_TARGET_RGB,
    AUXILIARY_RGB,
    DESIRED_RGB,
    HEADING_RGB,
    ROBOT_BODY_RGB,
    SAFETY_RGB,
    TRAIL_RGB,
)
from twin.recording.readback import rrd_series
from twin.recording.rerun_labels import CLEARANCE_M, Label, label_box, leader_end, place_labels
from twin.recording.rerun_panels import PANELS, TRUE_RANGE_RATE, Constants, _range_rate_panel
from twin.recording.rerun_panels import panel_values as values_of
from twin.recording.rerun_sink import RerunSink

DARK_BACKGROUND = (13, 13, 13)  # the 3D view's background, sampled from a screenshot
LIGHT_BACKGROUND = (255, 255, 255)  # the light theme's, at its brightest
PX_PER_M = {"1280x720": 140.0, "1920x1080": 230.0}  # the arena's scale, from the screenshots


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _orbit_path(radius_m: float = 1.0, wobble_m: float = 0.5) -> np.ndarray:
    """A path like the paper's runs: spirals round H between r_d - wobble and r_d + wobble."""
    t = np.linspace(0.0, 40.0 * np.pi, 4000)
    r = radius_m + wobble_m * np.exp(-t / 40.0) * np.sin(0.7 * t)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


@pytest.mark.parametrize("path", [None, "orbit"])
def test_circle_labels_stand_apart_off_the_path_and_lead_to_their_rims(path):
    """At the paper's radii (1, 0.7, 0.4 m) the three labels overlap neither each other nor
    H nor any circle's rim, keep the robot's clearance from its path (the disc it starts in
    before the run, the whole trail after), and each leader line ends on its own rim."""
    info = run_info(150.0)
    scale = PX_PER_M["1280x720"]
    xy = None if path is None else _orbit_path()
    labels = place_labels(info, xy, px_per_m=scale)
    assert [lb.text for lb in labels] == ["C_d  r = 1 m", "C_a  r = 0.7 m", "C_s  r = 0.4 m"]
    boxes = [label_box(lb, scale) for lb in labels]
    target = label_box(Label(0.0, 0.0, "H", ARENA_TARGET_RGB), scale)
    for a, b in itertools.combinations(boxes, 2):
        assert not _overlap(a, b), (a, b)
    points = _orbit_path() if path else None
    for box, lb, radius in zip(boxes, labels, (1.0, 0.7, 0.4), strict=True):
        assert not _overlap(box, target), box
        near = np.hypot(np.clip(0.0, box[0], box[2]), np.clip(0.0, box[1], box[3]))
        far = np.hypot(max(abs(box[0]), abs(box[2])), max(abs(box[1]), abs(box[3])))
        for rim in (1.0, 0.7, 0.4):  # no rim runs through the box
            assert not near <= rim <= far, (lb, rim)
        if points is not None:
            dx = np.maximum(np.maximum(box[0] - points[:, 0], 0), points[:, 0] - box[2])
            dy = np.maximum(np.maximum(box[1] - points[:, 1], 0), points[:, 1] - box[3])
            assert np.hypot(dx, dy).min() >= CLEARANCE_M - 1e-9, lb
        end = leader_end(lb, (0.0, 0.0), radius)
        assert np.hypot(*end) == pytest.approx(radius)


def _luminance(rgb) -> float:
    channel = np.asarray(rgb, dtype=float) / 255
    linear = np.where(channel <= 0.03928, channel / 12.92, ((channel + 0.055) / 1.055) ** 2.4)
    return float(linear @ [0.2126, 0.7152, 0.0722])


def _contrast(a, b) -> float:
    la, lb = sorted((_luminance(a), _luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


ARENA = {"robot body": ROBOT_BODY_RGB, "heading": HEADING_RGB, "target": ARENA_TARGET_RGB,
         "trail": TRAIL_RGB, "C_d": DESIRED_RGB, "C_a": AUXILIARY_RGB, "C_s": SAFETY_RGB}


@pytest.mark.parametrize("name", sorted(ARENA))
def test_arena_colours_read_on_the_dark_and_the_light_theme(name):
    rgb = ARENA[name]
    assert _contrast(rgb, DARK_BACKGROUND) >= 2.4, name
    assert _contrast(rgb, LIGHT_BACKGROUND) >= 2.4, name


def test_robot_heading_target_and_trail_are_distinct_colours():
    for (a, ca), (b, cb) in itertools.combinations(ARENA.items(), 2):
        assert np.linalg.norm(np.subtract(ca, cb)) > 60, (a, b)


def _blueprint_views(path):
    """{view id: (class, display name, {property entity: {component: value}})}."""
    reader = RrdReader(path)
    views, props = {}, {}
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch = chunk.to_record_batch()
        parts = chunk.entity_path.strip("/").split("/")
        if parts[0] != "view":
            continue
        row = {n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n}
        if len(parts) == 2 and "ViewBlueprint:class_identifier" in row:
            views[parts[1]] = (row["ViewBlueprint:class_identifier"][0],
                               row["ViewBlueprint:display_name"][0])
        elif len(parts) == 3:
            props.setdefault(parts[1], {}).update(row)
    return {k: (*v, props.get(k, {})) for k, v in views.items()}


@pytest.fixture(scope="module")
def law_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("law") / "run.rrd"
    info = law_run_info(6.0, ("sigma", "gain"))
    cols = synthetic_columns(6.0)
    cols["law_sigma"] = np.sin(cols["t_s"])
    cols["law_gain"] = np.linspace(0.0, 1.0, len(cols["t_s"]))
    sink = RerunSink(path, background=False)
    sink.open(info)
    for block in blocks(cols, []):
        sink.write(block)
    sink.close({"status": "ok"})
    return path, cols, info


def test_every_time_series_view_shows_the_whole_run_by_default(law_run):
    path, cols, info = law_run
    series = [v for v in _blueprint_views(path).values() if v[0] == "TimeSeries"]
    assert len(series) == len(PANELS) + 1  # and the law's panel
    for _kind, name, props in series:
        (x_range,) = props["TimeAxis:view_range"]
        assert x_range["start"] <= 0 and x_range["end"] >= cols["t_ns"][-1], name
        assert x_range["end"] == round(info.duration_s * 1e9), name
        assert props["TimeAxis:link"] == [1], name  # independent: its own range applies
        (visible,) = props["VisibleTimeRanges:ranges"]
        assert visible["range"] == {"start": None, "end": None}, name  # all data queried
        assert props["PlotLegend:visible"] == [False], name  # no box over the curves


def test_law_columns_are_a_diagnostics_panel(law_run):
    path, cols, _ = law_run
    t, values = rrd_series(path, "/plots/law")
    np.testing.assert_array_equal(t, cols["t_ns"])
    np.testing.assert_array_equal(values[:, 0], cols["law_sigma"])
    np.testing.assert_array_equal(values[:, 1], cols["law_gain"])
    names = [v[1] for v in _blueprint_views(path).values()]
    assert "Law diagnostics  ·  law_sigma blue, law_gain orange" in names


def test_true_range_rate_is_drawn_beside_the_estimate_when_traced():
    panel = _range_rate_panel(True)
    cols = synthetic_columns(1.0)
    cols[TRUE_RANGE_RATE] = np.gradient(cols["range_m"], cols["t_s"])
    got = values_of(panel, cols, Constants.from_info(run_info(1.0)))
    np.testing.assert_array_equal(got[:, 0], cols["range_rate_est_mps"])
    np.testing.assert_array_equal(got[:, 1], cols[TRUE_RANGE_RATE])
    assert [s.label for s in panel.series] == ["dr/dt (estimate)", "dr/dt (true)"]
    assert [s.label for s in _range_rate_panel(False).series] == ["dr/dt (estimate)"]


def test_events_table_hides_the_entity_and_time_columns_and_leads_with_the_time(tmp_path):
    path = tmp_path / "run.rrd"
    _, events, _ = drive([RerunSink(path)], duration_s=12.0)
    reader = RrdReader(path)
    texts = []
    for chunk in reader.stream().filter(content="/events").to_chunks():
        batch = chunk.to_record_batch()
        if "TextLog:text" in batch.schema.names:
            texts += [v[0] for v in batch.column("TextLog:text").to_pylist()]
    assert texts == [f"{e.t_ns / 1e9:8.3f} s  {e.kind}: {e.message}" for e in events]
    (events_view,) = [v for v in _blueprint_views(path).values() if v[0] == "TextLog"]
    columns = events_view[2]
    assert columns["TextLogColumns:timeline_columns"][0]["visible"] is False
    kinds = {c["kind"]: c["visible"] for c in columns["TextLogColumns:text_log_columns"]}
    assert kinds == {1: False, 2: True, 3: True}  # entity path hidden; level, body shown


def test_a_real_twin_run_has_its_trail_at_the_robot_at_every_tick(tmp_path):
    """Through ``twin run`` (MuJoCo, the recorder process): the newest trail point at every
    tick of trace.csv is within 1 cm of the robot's logged translation in run.rrd."""
    import subprocess
    import sys

    from twin.recording.csv_sink import read_trace_csv
    from twin.recording.readback import rrd_columns

    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "twin.cli", "run", "--set", "duration_s=6",
                           "--no-expect", "--quiet", "--out", str(out)],
                          capture_output=True, text=True, check=False, timeout=300)
    assert done.returncode == 0, done.stderr
    ticks = read_trace_csv(out / "trace.csv")["t_ns"]
    t_trail, strips = rrd_columns(out / "run.rrd", "/world/trail", "LineStrips3D:strips")
    t_robot, translation = rrd_columns(out / "run.rrd", "/world/robot", "Transform3D:translation")
    np.testing.assert_array_equal(t_trail, ticks)
    newest = np.array([row[0][-1][:2] for row in strips])
    robot = np.array([row[0][:2] for row in translation])
    i = np.searchsorted(t_trail, ticks, "right") - 1
    j = np.searchsorted(t_robot, ticks, "right") - 1
    gap = np.hypot(*(newest[i] - robot[j]).T)
    assert len(ticks) == 300 and gap.max() < 0.01
