"""Crash safety of the recordings: a `twin run` killed with SIGKILL, and a run that fails.

The SIGKILL tests run the real command line (`python -m twin.cli run`) on a long scenario
and kill it a moment after its files start growing, then read whatever it left with the official
readers. `twin run` writes its files in a recorder process (``recording.recorder_process``, in
its own session): killing the run process alone leaves that child to close every file with a
final ``error`` event; killing both (a power cut) leaves each file as far as its last flush.
The failing run is the real loop with a physics step that raises after 2 s, with either recorder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory

from tests.polling import poll_until
from twin.paths import DEFAULT_SCENARIO, REPO_ROOT
from twin.recording.csv_sink import read_trace_csv
from twin.recording.execute import execute
from twin.recording.readback import (
    iter_mcap_messages,
    mcap_metrics,
    read_mcap,
    read_rrd,
    rerun_executable,
    rrd_series,
)
from twin.recording.recorder_process import ABANDONED
from twin.recording.rerun_panels import PAPER_PANELS
from twin.recording.run_folder import prepare_run_dir
from twin.scenario import load_scenario
from twin.trace.writer import BLOCK_S

from .conftest import nan_in_physics_after

TRUE_RANGE = [s.label for s in PAPER_PANELS[0].series].index("r (true)")
"""Column of the true range in /plots/range (the measured range comes first, drawn under it)."""

NS = 1_000_000_000
BLOCK_NS = round(BLOCK_S * NS)


def wait_for_rows(path, rows, timeout_s=60.0):
    """Poll trace.csv until it holds ``rows`` data lines (the run is well under way)."""
    poll_until(lambda: path.exists() and path.read_bytes().count(b"\n") > rows, timeout_s,
               f"{path} with {rows} rows")


def _stat(pid):
    """(state, parent pid) of a process from /proc (raises OSError once it is gone)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return fields[0], int(fields[1])


def children(pid):
    """Process ids whose parent is ``pid``."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if _stat(entry)[1] == pid:
                    found.append(int(entry))
            except OSError:
                continue
    return found


def wait_gone(pid, timeout_s=60.0):
    """Wait until ``pid`` (an orphan, not ours to reap) has exited or is a zombie."""
    def gone() -> bool:
        try:
            return _stat(pid)[0] in ("Z", "X")
        except OSError:
            return True

    poll_until(gone, timeout_s, f"process {pid} gone")


def kill_twin_run(out, *, recorder_too):
    """Start a long `twin run` in its own process group and SIGKILL it once its trace is under
    way; with ``recorder_too`` its recorder process as well (both stopped first, so neither
    acts on the other's death; the recorder has its own session, outside the group).

    The Python loop runs here: how far run.rrd trails trace.csv at the kill is wall time (rerun
    writes from its own thread), and the bounds below are in blocks of the Python loop's pace;
    the compiled loop makes blocks about three times as fast, and the recording the same."""
    command = [sys.executable, "-m", "twin.cli", "run", str(DEFAULT_SCENARIO),
               "--set", "duration_s=900", "--out", str(out), "--no-expect", "--quiet",
               "--engine", "python"]
    process = subprocess.Popen(command, cwd=REPO_ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, start_new_session=True)
    try:
        wait_for_rows(out / "trace.csv", rows=3000)  # 60 s simulated, a few s of wall time
        (recorder,) = children(process.pid)
        if recorder_too:
            os.kill(recorder, signal.SIGSTOP)
            os.killpg(process.pid, signal.SIGSTOP)
            os.killpg(process.pid, signal.SIGKILL)
            os.kill(recorder, signal.SIGKILL)
        else:
            os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == -signal.SIGKILL
    wait_gone(recorder)


@pytest.fixture(scope="module")
def orphaned_run(tmp_path_factory):
    """The run process killed alone: its recorder process closes the files."""
    out = tmp_path_factory.mktemp("orphaned") / "run"
    kill_twin_run(out, recorder_too=False)
    return out


def test_killed_run_process_leaves_every_row_it_sent_in_every_file(orphaned_run):
    assert not (orphaned_run / "summary.json").exists()
    trace = read_trace_csv(orphaned_run / "trace.csv")
    assert trace["t_ns"].size >= 3000
    t, values = rrd_series(orphaned_run / "run.rrd", "/plots/range")
    np.testing.assert_array_equal(t, trace["t_ns"])  # one child hands each sink the same blocks
    np.testing.assert_array_equal(values[:, TRUE_RANGE], trace["range_m"])
    metrics = mcap_metrics(orphaned_run / "run.mcap")
    np.testing.assert_array_equal(metrics["t_ns"], trace["t_ns"])
    np.testing.assert_array_equal(metrics["range_m"], trace["range_m"])


def test_killed_run_process_leaves_closed_recordings_ending_in_an_error(orphaned_run):
    done = subprocess.run([rerun_executable(), "rrd", "verify", str(orphaned_run / "run.rrd")],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    rrd, mcap = read_rrd(orphaned_run / "run.rrd"), read_mcap(orphaned_run / "run.mcap")
    assert not rrd.truncated and rrd.summary is None and rrd.has_blueprint
    with (orphaned_run / "run.mcap").open("rb") as f:
        assert make_reader(f).get_summary() is not None  # footer and summary section written
    assert not mcap.truncated and "summary" not in mcap.metadata
    last_row = int(read_trace_csv(orphaned_run / "trace.csv")["t_ns"][-1])
    for events in (rrd.events, mcap.events):
        assert events[-1].kind == "error" and events[-1].message == ABANDONED
        assert events[-1].t_ns == last_row


def test_twin_inspect_says_the_orphaned_run_did_not_finish(orphaned_run):
    done = subprocess.run([sys.executable, "-m", "twin.cli", "inspect",
                           str(orphaned_run)],
                          capture_output=True, text=True, check=False, cwd=REPO_ROOT)
    assert done.returncode == 1
    assert "TRUNCATED" not in done.stdout and done.stdout.count(", complete") == 2
    assert "summary.json: missing" in done.stdout
    problem = f"problem: {orphaned_run / 'summary.json'}: missing, the run did not finish"
    assert problem in done.stdout and done.stdout.rstrip().endswith(ABANDONED)


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    """The run process and its recorder process killed together."""
    out = tmp_path_factory.mktemp("killed") / "run"
    kill_twin_run(out, recorder_too=True)
    return out


def test_killed_run_leaves_no_summary_but_a_trace(killed_run):
    assert not (killed_run / "summary.json").exists()
    assert read_trace_csv(killed_run / "trace.csv")["t_ns"].size >= 3000


def test_killed_rrd_reads_up_to_its_last_flush(killed_run):
    trace = read_trace_csv(killed_run / "trace.csv")
    report = read_rrd(killed_run / "run.rrd")
    assert report.truncated and report.summary is None and report.has_blueprint
    t, values = rrd_series(killed_run / "run.rrd", "/plots/range")
    assert len(t) >= 2500
    n = min(len(t), trace["t_ns"].size)  # the CSV, written first, may be a block ahead
    np.testing.assert_array_equal(t[:n], trace["t_ns"][:n])
    np.testing.assert_array_equal(values[:n, TRUE_RANGE], trace["range_m"][:n])
    # one send per block: the SDK's batch still in memory, the send and the block in progress
    assert abs(int(trace["t_ns"][-1]) - int(t[-1])) < 4 * BLOCK_NS


def test_killed_rrd_fails_verify_as_rerun_documents(killed_run):
    done = subprocess.run([rerun_executable(), "rrd", "verify", str(killed_run / "run.rrd")],
                          capture_output=True, text=True, check=False)
    assert done.returncode != 0  # no footer; RrdReader.stream() still read it above


def test_killed_mcap_reads_up_to_its_last_chunk(killed_run):
    trace = read_trace_csv(killed_run / "trace.csv")
    with (killed_run / "run.mcap").open("rb") as f:
        reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
        metrics = []
        try:
            for _s, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=False):
                if channel.topic == "/metrics":
                    metrics.append((message.log_time, decoded.range_m))
        except McapError:
            pass  # the data ends without a footer
    t = np.array([m[0] for m in metrics])
    assert len(t) >= 2500
    # The recorder writes each block to trace.csv, then run.rrd, then run.mcap: at the kill the
    # CSV may be a block ahead, so compare the common prefix and bound the gap.
    n = min(len(t), trace["t_ns"].size)
    np.testing.assert_array_equal(t[:n], trace["t_ns"][:n])
    np.testing.assert_array_equal([m[1] for m in metrics][:n], trace["range_m"][:n])
    assert abs(int(trace["t_ns"][-1]) - int(t[-1])) < 1.5 * BLOCK_NS  # a chunk per block
    report = read_mcap(killed_run / "run.mcap")
    assert report.truncated and "summary" not in report.metadata
    tf = iter_mcap_messages(killed_run / "run.mcap", ("/tf",))
    poses = sum(len(m.transforms) for _, _, m in tf)
    assert poses == report.channels["/metrics"].messages  # a block's poses and metrics together


def test_twin_inspect_reports_the_killed_run_as_truncated(killed_run):
    done = subprocess.run([sys.executable, "-m", "twin.cli", "inspect", str(killed_run)],
                          capture_output=True, text=True, check=False, cwd=REPO_ROOT)
    assert done.returncode == 1
    assert done.stdout.count("TRUNCATED") == 2
    assert "summary.json: missing" in done.stdout


@pytest.fixture(scope="module", params=["process", "inline"])
def failed_run(tmp_path_factory, request):
    patch = pytest.MonkeyPatch()
    try:
        with nan_in_physics_after(patch, 2.0):
            scenario = load_scenario(DEFAULT_SCENARIO, {"duration_s": 10.0})
            out = prepare_run_dir(scenario, tmp_path_factory.mktemp("failed") / "run")
            summary = execute(scenario, out, record=True, recorder=request.param)
    finally:
        patch.undo()
    return out, summary


def test_failed_run_writes_summary_with_status_error(failed_run):
    out, summary = failed_run
    written = json.loads((out / "summary.json").read_text())
    assert written["status"] == summary["status"] == "error"
    assert "diverged" in written["error"]


def test_failed_run_closes_both_recordings(failed_run):
    out, summary = failed_run
    done = subprocess.run([rerun_executable(), "rrd", "verify", str(out / "run.rrd")],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    rrd = read_rrd(out / "run.rrd")
    assert not rrd.truncated and rrd.summary["status"] == "error"
    with (out / "run.mcap").open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None  # footer and summary written
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert json.loads(metadata["summary"]["json"])["status"] == "error"
    mcap = read_mcap(out / "run.mcap")
    assert not mcap.truncated
    rows = summary["ticks"]
    assert rrd.entities["/plots/range"].rows == mcap.channels["/metrics"].messages == rows


def test_failed_run_records_the_error_event(failed_run):
    out, _ = failed_run
    for events in (read_rrd(out / "run.rrd").events, read_mcap(out / "run.mcap").events):
        assert events[-1].kind == "error" and events[-1].level == "ERROR"
