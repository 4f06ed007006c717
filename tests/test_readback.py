"""Read-back of run folders, `twin inspect` and `twin view` (the no-display path)."""

from __future__ import annotations

import json

import pytest
import tomli_w

from tests.recording_fixtures import SCENARIO, drive
from twin.cli import main
from twin.cli.view import has_display
from twin.errors import RecordingError
from twin.recording.csv_sink import CsvSink
from twin.recording.mcap_sink import McapSink
from twin.recording.readback import (
    iter_mcap_messages,
    mcap_metrics,
    read_mcap,
    read_rrd,
    read_run,
)
from twin.recording.rerun_sink import RerunSink


def write_run(run_dir, duration_s=20.0, fail_at_s=None):
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "scenario.toml").write_text(tomli_w.dumps(dict(SCENARIO, duration_s=duration_s)))
    sinks = [CsvSink(run_dir / "trace.csv"), RerunSink(run_dir / "run.rrd"),
             McapSink(run_dir / "run.mcap")]
    cols, events, summary = drive(sinks, duration_s, fail_at_s=fail_at_s)
    (run_dir / "summary.json").write_text(json.dumps(summary))
    return cols, events, summary


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("readback") / "run"
    cols, events, summary = write_run(path)
    return path, cols, events, summary


def cut(src, dst, fraction):
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])


def test_read_run_sees_every_file(run_dir):
    path, cols, _, summary = run_dir
    report = read_run(path)
    n = len(cols["t_ns"])
    assert report.problems == ()
    assert report.summary == summary and report.scenario["name"] == "synthetic"
    assert report.trace.rows == n and report.trace.last_s == pytest.approx(cols["t_s"][-1])
    assert report.rrd.entities["/plots/range"].rows == n and not report.rrd.truncated
    assert report.mcap.channels["/metrics"].messages == n and not report.mcap.truncated
    assert report.mcap.span_ns == (0, int(cols["t_ns"][-1]))


def test_both_recordings_hold_the_same_events(run_dir):
    path, _, events, _ = run_dir
    report = read_run(path)
    expected = [(e.t_ns, e.kind, e.message) for e in events]
    assert [(e.t_ns, e.kind, e.message) for e in report.rrd.events] == expected
    assert [(e.t_ns, e.kind, e.message) for e in report.mcap.events] == expected


def test_metrics_columns_come_back_in_time_order(run_dir):
    path, cols, _, _ = run_dir
    metrics = mcap_metrics(path / "run.mcap")
    assert (metrics["t_ns"] == cols["t_ns"]).all()
    assert (metrics["stale"] == cols["stale"]).all()


def test_truncated_rrd_is_read_up_to_the_cut(run_dir, tmp_path):
    # a 20 s file: the opening blueprint (about 180 kB, 22 %), the rows, then at close the
    # final blueprint (another 22 %) and the summary; cut inside the rows
    cut(run_dir[0] / "run.rrd", tmp_path / "cut.rrd", 0.5)
    report = read_rrd(tmp_path / "cut.rrd")
    rows = report.entities["/plots/range"].rows
    assert report.truncated and report.summary is None
    assert 0 < rows < len(run_dir[1]["t_ns"])
    robot = report.entities["/world/robot"].rows
    assert rows - 100 <= robot <= rows  # sent together every 2 s (100 rows): cut within one send


def test_truncated_mcap_is_read_up_to_the_cut(run_dir, tmp_path):
    cut(run_dir[0] / "run.mcap", tmp_path / "cut.mcap", 0.5)
    report = read_mcap(tmp_path / "cut.mcap")
    assert report.truncated and "summary" not in report.metadata
    assert 0 < report.channels["/metrics"].messages < len(run_dir[1]["t_ns"])
    poses = sum(len(m.transforms) for _, _, m in iter_mcap_messages(tmp_path / "cut.mcap", ["/tf"]))
    assert poses == report.channels["/metrics"].messages  # a block's poses and metrics together


def test_missing_file_is_an_error_naming_it(tmp_path):
    with pytest.raises(RecordingError, match="run.rrd"):
        read_rrd(tmp_path / "run.rrd")
    with pytest.raises(RecordingError, match="not a run folder"):
        read_run(tmp_path / "nothing")


def test_broken_summary_is_a_problem_not_a_crash(run_dir, tmp_path):
    (tmp_path / "summary.json").write_text("{not json")
    (tmp_path / "run.mcap").write_bytes((run_dir[0] / "run.mcap").read_bytes())
    report = read_run(tmp_path)
    assert report.summary is None and report.mcap is not None
    assert any("summary.json" in p for p in report.problems)


def test_twin_inspect_prints_counts_events_and_summary(run_dir, capsys):
    path, cols, events, _ = run_dir
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "summary.json: status ok" in out
    assert f"trace.csv: {len(cols['t_ns'])} rows" in out
    assert "run.rrd:" in out and "run.mcap:" in out and "complete" in out
    assert "foxglove.FrameTransforms" in out and "/plots/range" in out
    assert f"events (run.mcap): {len(events)}" in out and events[0].kind in out


def test_twin_inspect_says_truncated(run_dir, tmp_path, capsys):
    for name in ("trace.csv", "scenario.toml"):
        (tmp_path / name).write_bytes((run_dir[0] / name).read_bytes())
    cut(run_dir[0] / "run.rrd", tmp_path / "run.rrd", 0.5)
    cut(run_dir[0] / "run.mcap", tmp_path / "run.mcap", 0.5)
    assert main(["inspect", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert out.count("TRUNCATED") == 2
    assert "summary.json: missing" in out


def test_twin_inspect_json(run_dir, capsys):
    assert main(["inspect", str(run_dir[0]), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["mcap"]["channels"]["/tf"]["schema"] == "foxglove.FrameTransforms"
    assert report["rrd"]["truncated"] is False


def test_twin_inspect_refuses_a_missing_folder(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "nope")]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_twin_view_without_display_prints_how(run_dir, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert main(["view", str(run_dir[0])]) == 0
    out = capsys.readouterr().out
    assert "No display here" in out
    assert f"rerun {run_dir[0] / 'run.rrd'}" in out and "rerun rrd verify" in out


def test_has_display_rules():
    assert not has_display({}, "linux")
    assert has_display({"DISPLAY": ":0"}, "linux")
    assert has_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    assert has_display({}, "darwin")


def test_twin_view_needs_a_recording(tmp_path, capsys):
    assert main(["view", str(tmp_path)]) == 2
    assert "no run.rrd" in capsys.readouterr().err
