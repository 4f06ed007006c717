"""RecorderProcess: sinks in a child process write what they write in-process, a failing sink
reaches the parent as RecordingError, a dead child never hangs it, and a dead or interrupted
parent still leaves closed files. Real child processes, real files, the official readers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.polling import poll_until
from tests.recording_fixtures import blocks, drive, run_info, synthetic_columns, synthetic_events
from twin.cli import main
from twin.errors import RecordingError
from twin.paths import DEFAULT_SCENARIO, REPO_ROOT
from twin.recording.csv_sink import CsvSink, read_trace_csv
from twin.recording.mcap_sink import McapSink
from twin.recording.readback import (
    mcap_metrics,
    read_mcap,
    read_rrd,
    rerun_executable,
    rrd_series,
)
from twin.recording.recorder_process import (
    ABANDONED,
    RecorderProcess,
    SinkSpec,
    SinkSpecError,
    block_layout,
    pack_block,
    unpack_block,
)
from twin.recording.rerun_sink import PANELS, RerunSink
from twin.scenario import load_scenario
from twin.sim.loop import run_scenario
from twin.trace.columns import COLUMN_NAMES

pytestmark = pytest.mark.timeout(120)


def all_specs(folder: Path) -> list[SinkSpec]:
    return [SinkSpec("csv", folder / "trace.csv"), SinkSpec("rerun", folder / "run.rrd"),
            SinkSpec("mcap", folder / "run.mcap")]


def verify_rrd(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([rerun_executable(), "rrd", "verify", str(path)],
                          capture_output=True, text=True, check=False)


def wait_gone(pid: int, timeout_s: float = 60.0) -> None:
    """Wait until ``pid`` (not our child) has exited: gone from /proc, or a zombie."""
    def gone() -> bool:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        return state in ("Z", "X")

    poll_until(gone, timeout_s, f"process {pid} gone")


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The same synthetic 30 s run through in-process sinks and through a RecorderProcess."""
    inline, child = tmp_path_factory.mktemp("inline"), tmp_path_factory.mktemp("child")
    drive([CsvSink(inline / "trace.csv"), RerunSink(inline / "run.rrd", background=False),
           McapSink(inline / "run.mcap", background=False)], 30.0)
    cols, events, summary = drive([RecorderProcess(all_specs(child))], 30.0)
    return inline, child, cols, events, summary


def test_pack_block_round_trips_values_dtypes_and_events():
    cols = synthetic_columns(3.0)
    events = synthetic_events(cols)
    block = blocks(cols, events)[2]
    layout = block_layout(block)
    back = unpack_block(pack_block(block, None), layout)
    assert unpack_block(pack_block(block, layout), ((), ())).columns.keys() == block.columns.keys()
    assert (back.start, back.stop, back.events) == (block.start, block.stop, block.events)
    assert list(back.columns) == list(COLUMN_NAMES)
    for name, array in block.columns.items():
        assert back.columns[name].dtype == array.dtype
        np.testing.assert_array_equal(back.columns[name], array)
        assert not back.columns[name].flags.writeable


def test_trace_csv_is_byte_identical_to_the_in_process_sink(pair):
    inline, child, cols, _, _ = pair
    assert (child / "trace.csv").read_bytes() == (inline / "trace.csv").read_bytes()
    assert read_trace_csv(child / "trace.csv")["t_ns"].size == cols["t_ns"].size


def test_rrd_holds_the_same_values_events_and_summary(pair):
    inline, child, _, events, summary = pair
    assert verify_rrd(child / "run.rrd").returncode == 0
    for panel in PANELS:
        t_child, v_child = rrd_series(child / "run.rrd", f"/{panel.entity}")
        t_inline, v_inline = rrd_series(inline / "run.rrd", f"/{panel.entity}")
        np.testing.assert_array_equal(t_child, t_inline)
        np.testing.assert_array_equal(v_child, v_inline)
    report, expected = read_rrd(child / "run.rrd"), read_rrd(inline / "run.rrd")
    assert report.events == expected.events and len(report.events) == len(events)
    assert report.summary == expected.summary == summary


def test_mcap_holds_the_same_messages_events_and_summary(pair):
    inline, child, cols, _, summary = pair
    metrics, expected = mcap_metrics(child / "run.mcap"), mcap_metrics(inline / "run.mcap")
    assert metrics.keys() == expected.keys()
    for name in metrics:
        np.testing.assert_array_equal(metrics[name], expected[name])
    assert metrics["t_ns"].size == cols["t_ns"].size
    report, other = read_mcap(child / "run.mcap"), read_mcap(inline / "run.mcap")
    assert not report.truncated and report.events == other.events
    assert report.metadata_json("summary") == summary


def test_sink_spec_names_the_bad_kind():
    with pytest.raises(SinkSpecError, match="kind = 'parquet'"):
        SinkSpec("parquet", Path("x"))


def feed(recorder: RecorderProcess, seconds: float = 20.0) -> None:
    """open, every block, close: what the loop does."""
    cols = synthetic_columns(seconds)
    recorder.open(run_info(seconds))
    for block in blocks(cols, synthetic_events(cols)):
        recorder.write(block)
    recorder.close({"status": "ok"})


def test_a_file_in_a_missing_folder_is_a_recording_error_naming_it(tmp_path):
    path = tmp_path / "no" / "such" / "trace.csv"
    recorder = RecorderProcess([SinkSpec("csv", path)])
    with pytest.raises(RecordingError, match="FileNotFoundError") as raised:
        feed(recorder)
    assert "csv sink" in str(raised.value) and str(path) in str(raised.value)
    assert "exit status 1" in str(raised.value)
    recorder.write(blocks(synthetic_columns(1.0), [])[0])  # raised once; later calls are quiet
    recorder.close(None)


def test_a_folder_where_the_file_should_be_closes_the_others_with_the_error(tmp_path):
    (tmp_path / "run.mcap").mkdir()
    recorder = RecorderProcess(all_specs(tmp_path))
    with pytest.raises(RecordingError, match="mcap sink") as raised:
        feed(recorder)
    assert "IsADirectoryError" in str(raised.value)
    assert str(tmp_path / "run.mcap") in str(raised.value)
    assert verify_rrd(tmp_path / "run.rrd").returncode == 0  # opened before: finalised
    last = read_rrd(tmp_path / "run.rrd").events[-1]
    assert last.kind == "error" and "recording failed: mcap sink" in last.message


def test_a_twin_run_whose_trace_cannot_be_written_exits_1_naming_it(tmp_path, capsys,
                                                                   monkeypatch):
    from twin.cli import run as run_command

    out = tmp_path / "run"
    claim = run_command.prepare_run_dir

    def then_block_the_trace(*args, **kwargs):  # a non-empty --out is refused before this
        folder = claim(*args, **kwargs)
        (folder / "trace.csv").mkdir()
        return folder

    monkeypatch.setattr(run_command, "prepare_run_dir", then_block_the_trace)
    code = main(["run", str(DEFAULT_SCENARIO), "--out", str(out), "--set", "duration_s=20",
                 "--no-record", "--no-expect"])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    said = " ".join([str(summary["error"]), *summary.get("sink_errors", [])])
    assert "csv sink" in said and "trace.csv" in said and "IsADirectoryError" in said
    assert "trace.csv" in capsys.readouterr().err


def test_a_killed_child_raises_at_the_next_write_and_never_hangs(tmp_path):
    cols = synthetic_columns(20.0)
    recorder = RecorderProcess(all_specs(tmp_path))
    recorder.open(run_info(20.0))
    todo = blocks(cols, [])
    recorder.write(todo[0])
    os.kill(recorder.pid, signal.SIGKILL)
    with pytest.raises(RecordingError, match="killed by signal 9"):
        for block in todo[1:]:
            recorder.write(block)
            time.sleep(0.01)
    recorder.close({"status": "ok"})  # already reported: no second error, no wait


def test_a_child_that_stops_reading_is_killed_not_waited_for(tmp_path):
    recorder = RecorderProcess([SinkSpec("csv", tmp_path / "trace.csv")], close_timeout_s=1.0)
    recorder.open(run_info(300.0))
    os.kill(recorder.pid, signal.SIGSTOP)
    time.sleep(0.1)  # the child's reader thread has emptied the pipe for the last time
    with pytest.raises(RecordingError, match="stopped reading for 1 s: killed"):
        for block in blocks(synthetic_columns(300.0), []):  # about 1.3 MB, more than the pipe
            recorder.write(block)
    recorder.close({"status": "ok"})


def test_close_kills_a_child_that_does_not_finish(tmp_path):
    recorder = RecorderProcess([SinkSpec("csv", tmp_path / "trace.csv")], close_timeout_s=1.0)
    recorder.open(run_info(5.0))
    os.kill(recorder.pid, signal.SIGSTOP)
    start = time.monotonic()
    with pytest.raises(RecordingError, match="did not finish within 1 s"):
        recorder.close({"status": "ok"})
    assert time.monotonic() - start < 30


def test_a_run_on_the_real_loop_matches_the_inline_recorder(tmp_path):
    scenario = load_scenario(DEFAULT_SCENARIO, {"duration_s": 10.0})
    (tmp_path / "p").mkdir()
    child = run_scenario(scenario, [RecorderProcess(all_specs(tmp_path / "p"))])
    inline = run_scenario(scenario, [CsvSink(tmp_path / "trace.csv")])
    assert child.summary["status"] == inline.summary["status"] == "ok"
    assert "sink_errors" not in child.summary
    assert (tmp_path / "p" / "trace.csv").read_bytes() == (tmp_path / "trace.csv").read_bytes()


PARENT = """
import os, signal, sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from twin.recording.recorder_process import RecorderProcess, SinkSpec
from tests.recording_fixtures import blocks, run_info, synthetic_columns, synthetic_events
out = Path(sys.argv[1])
cols = synthetic_columns(20.0)
recorder = RecorderProcess([SinkSpec("csv", out / "trace.csv"), SinkSpec("rerun", out / "run.rrd"),
                            SinkSpec("mcap", out / "run.mcap")])
recorder.open(run_info(20.0))
for block in blocks(cols, synthetic_events(cols)):
    recorder.write(block)
print(recorder.pid, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.fixture(scope="module")
def orphaned(tmp_path_factory):
    """A parent that sends every block of a 20 s run, then SIGKILLs itself before close."""
    out = tmp_path_factory.mktemp("orphaned")
    done = subprocess.run([sys.executable, "-c", PARENT, str(out), str(REPO_ROOT)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == -signal.SIGKILL, done.stderr
    wait_gone(int(done.stdout.split()[0]))
    return out, synthetic_columns(20.0)


def test_a_killed_parent_leaves_every_row_it_sent(orphaned):
    out, cols = orphaned
    n = cols["t_ns"].size
    assert read_trace_csv(out / "trace.csv")["t_ns"].size == n
    assert read_rrd(out / "run.rrd").entities["/plots/range"].rows == n
    assert read_mcap(out / "run.mcap").channels["/metrics"].messages == n


def test_a_killed_parent_leaves_closed_recordings_ending_in_an_error_event(orphaned):
    out, cols = orphaned
    assert verify_rrd(out / "run.rrd").returncode == 0
    rrd, mcap = read_rrd(out / "run.rrd"), read_mcap(out / "run.mcap")
    assert not rrd.truncated and rrd.summary is None
    assert not mcap.truncated and "summary" not in mcap.metadata
    for events in (rrd.events, mcap.events):
        assert events[-1].kind == "error" and events[-1].level == "ERROR"
        assert ABANDONED in events[-1].message
        assert events[-1].t_ns == int(cols["t_ns"][-1])


def test_ctrl_c_during_twin_run_leaves_a_summary_and_closed_files(tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, "-m", "twin.cli", "run", str(DEFAULT_SCENARIO),
               "--set", "duration_s=900", "--out", str(out), "--no-expect", "--quiet"]
    process = subprocess.Popen(command, cwd=REPO_ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        def under_way() -> bool:
            assert process.poll() is None, "the run ended before it was interrupted"
            trace = out / "trace.csv"
            return trace.exists() and trace.read_bytes().count(b"\n") > 1000

        poll_until(under_way, 60, "1000 rows in trace.csv")
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130 and "interrupted" in stderr, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error" and "interrupted" in summary["error"]
    assert "sink_errors" not in summary
    assert verify_rrd(out / "run.rrd").returncode == 0
    rrd, mcap = read_rrd(out / "run.rrd"), read_mcap(out / "run.mcap")
    assert rrd.summary["status"] == "error" and not mcap.truncated
    assert mcap.metadata_json("summary")["status"] == "error"
    rows = read_trace_csv(out / "trace.csv")["t_ns"].size
    assert rows == summary["ticks"] == mcap.channels["/metrics"].messages
