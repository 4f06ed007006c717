"""Run folders are never reused by accident, never written twice at once, and a disk error
ends in a readable verdict; twin inspect and twin plot on damaged folders (issue 17, cases
1, 7, 8, 9)."""

from __future__ import annotations

import errno
import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from twin.cli import main
from twin.errors import RunFolderError
from twin.paths import REPO_ROOT
from twin.recording import run_folder
from twin.recording.csv_sink import CsvSink
from twin.recording.damage import find_damage
from twin.recording.folder_claim import LOCK_NAME, MARKER_NAME, claim_folder, release_folder
from twin.scenario import load_scenario

from .conftest import PAPER_MULTI

SHORT = ["--set", "duration_s=2", "--no-expect", "--quiet"]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != LOCK_NAME}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """One complete recorded run (2 s) to copy and damage."""
    out = tmp_path_factory.mktemp("recorded") / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT]) == 0
    return out


def test_out_into_a_run_folder_is_refused_and_changes_nothing(recorded, capsys):
    before = snapshot(recorded)
    code = main(["run", str(PAPER_MULTI), "--out", str(recorded), "--set", "duration_s=1",
                 "--no-record", "--no-expect", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith(f"twin: error: --out = '{recorded}': is not empty")
    assert "--overwrite" in err[0]
    assert snapshot(recorded) == before


def test_overwrite_clears_what_a_run_writes_and_only_that(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT, "--plot"]) == 0
    (out / "notes.txt").write_text("mine")
    assert main(["run", str(PAPER_MULTI), "--out", str(out), "--overwrite", "--no-record",
                 "--set", "duration_s=1", "--no-expect", "--quiet"]) == 0
    names = {p.name for p in out.iterdir()}
    assert names == {"scenario.toml", "summary.json", "trace.csv", "notes.txt", MARKER_NAME}
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "summary.json").read_text())["ticks"] == 50  # the new run alone
    marker = json.loads((out / MARKER_NAME).read_text())
    assert marker["command"] == "twin run" and marker["state"] == "done"
    assert marker["files"] == ["scenario.toml", "summary.json", "trace.csv"]


def test_two_runs_cannot_hold_one_folder(tmp_path):
    out = tmp_path / "run"
    claim_folder(out, run_folder.RUN_OUTPUTS)
    try:
        other = subprocess.run(
            [sys.executable, "-m", "twin.cli", "run", str(PAPER_MULTI), "--out", str(out),
             *SHORT], capture_output=True, text=True, cwd=REPO_ROOT, check=False)
        assert other.returncode == 2
        assert "is being written by another run" in other.stderr
        assert "Traceback" not in other.stderr
        assert not (out / "scenario.toml").exists()
    finally:
        release_folder(out)


def test_concurrent_runs_into_one_folder_one_wins(tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, "-m", "twin.cli", "run", str(PAPER_MULTI), "--out", str(out),
               *SHORT]
    first = subprocess.Popen(command, cwd=REPO_ROOT, stderr=subprocess.PIPE, text=True)
    second = subprocess.Popen(command, cwd=REPO_ROOT, stderr=subprocess.PIPE, text=True)
    codes = sorted([first.wait(timeout=120), second.wait(timeout=120)])
    first.stderr.close()
    second.stderr.close()
    assert codes == [0, 2]
    assert find_damage(out) == []  # the winner's run, whole


@pytest.mark.parametrize("where", ["file", "/proc/x", "under-a-file"])
def test_out_that_cannot_be_a_folder_is_one_line(tmp_path, capsys, where):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = {"file": blocker, "/proc/x": Path("/proc/x"), "under-a-file": blocker / "o"}[where]
    assert main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("twin: error: --out = ")
    assert blocker.read_text() == "x"


def test_dryrun_and_lab_refuse_a_non_empty_out(recorded, capsys):
    before = snapshot(recorded)
    assert main(["lab", "--qtm", "127.0.0.1:1", "--robot", "127.0.0.1:1", "--out",
                 str(recorded)]) == 2
    assert main(["dryrun", "--out", str(recorded)]) == 2
    assert capsys.readouterr().err.count("is not empty") == 2
    assert snapshot(recorded) == before


class FullDisk:
    """A sink whose writes fail as on a full disk after ``ok_blocks`` blocks."""

    def __init__(self, path: Path, ok_blocks: int) -> None:
        self.inner = CsvSink(path)
        self.left = ok_blocks

    def open(self, info):
        self.inner.open(info)

    def write(self, block):
        if self.left == 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.left -= 1
        self.inner.write(block)

    def close(self, summary):
        self.inner.close(summary)


def test_full_disk_ends_in_status_error_naming_the_file(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"

    def sinks(out_dir, record, recorder="process"):
        return [run_folder.NamedSink(FullDisk(out_dir / "trace.csv", 2), "trace.csv")]

    monkeypatch.setattr(run_folder, "run_sinks", sinks)
    code = main(["run", str(PAPER_MULTI), "--out", str(out), "--set", "duration_s=6",
                 "--no-expect", "--recorder", "inline"])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error"
    assert "cannot write trace.csv: No space left on device" in summary["error"]
    assert "trace.csv" in err
    rows = (out / "trace.csv").read_text().splitlines()
    assert len(rows) > 1 and all(r.count(",") == rows[0].count(",") for r in rows)


def test_summary_that_cannot_be_written_keeps_no_half_file(tmp_path, monkeypatch):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text('{"status": "ok"}\n')

    def fail(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(run_folder.os, "fsync", fail)
    with pytest.raises(Exception, match="cannot write .*summary.json: No space left"):
        run_folder.write_summary(out, {"status": "ok", "x": 1})
    assert json.loads((out / "summary.json").read_text()) == {"status": "ok"}
    assert not (out / "summary.json.tmp").exists()


def _tiny_tmpfs(path: Path) -> bool:
    path.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(path)],
                          capture_output=True, check=False)
    return done.returncode == 0


def test_a_real_full_disk_leaves_a_readable_trace_and_one_line(tmp_path):
    disk = tmp_path / "disk"
    if not _tiny_tmpfs(disk):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        done = subprocess.run(
            [sys.executable, "-m", "twin.cli", "run", str(PAPER_MULTI), "--out",
             str(disk / "run"), "--set", "duration_s=20", "--no-expect"],
            capture_output=True, text=True, cwd=REPO_ROOT, check=False)
        assert done.returncode == 1 and "Traceback" not in done.stderr
        assert "No space left on device" in done.stderr
        assert "twin: error: cannot write" in done.stderr or "recording failed" in done.stderr
        trace = (disk / "run" / "trace.csv").read_bytes()
        assert trace.startswith(b"t_ns,") and len(trace) > 1000
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_claim_refuses_a_folder_it_cannot_write(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise PermissionError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr("twin.recording.folder_claim.os.open", refuse)
    with pytest.raises(RunFolderError, match="is not writable: Read-only file system"):
        claim_folder(tmp_path / "ro", run_folder.RUN_OUTPUTS)


def test_inspect_exit_1_for_each_kind_of_damage(recorded, tmp_path, capfd):
    def inspect(folder):
        """The real command (exit status, stderr) for the whole run and the cut trace."""
        done = subprocess.run([sys.executable, "-m", "twin.cli", "inspect", str(folder)],
                              capture_output=True, text=True, cwd=REPO_ROOT, check=False)
        assert "Traceback" not in done.stderr
        return done.returncode, done.stdout

    def inspect_here(folder):
        """The same entry function in this process (the imports paid once), fd-level output."""
        code = main(["inspect", str(folder)])
        out, err = capfd.readouterr()
        assert "Traceback" not in err
        return code, out

    assert inspect(recorded)[0] == 0
    cases = {}
    for name in ("half", "flip", "cut", "list", "missing"):
        copy = tmp_path / name
        subprocess.run(["cp", "-r", str(recorded), str(copy)], check=True)
        cases[name] = copy
    trace = (cases["half"] / "trace.csv").read_bytes()
    (cases["half"] / "trace.csv").write_bytes(trace[: len(trace) // 2])
    for name in ("run.rrd", "run.mcap"):
        data = bytearray((cases["flip"] / name).read_bytes())
        middle = len(data) // 2
        data[middle:middle + 64] = bytes(b ^ 0xFF for b in data[middle:middle + 64])
        (cases["flip"] / name).write_bytes(bytes(data))
        whole = (cases["cut"] / name).read_bytes()
        (cases["cut"] / name).write_bytes(whole[: len(whole) // 2])
    (cases["list"] / "summary.json").write_text("[1, 2, 3]\n")
    (cases["missing"] / "run.mcap").unlink()
    not_a_run = tmp_path / "notes"
    not_a_run.mkdir()
    (not_a_run / "a.txt").write_text("x")

    code, text = inspect(cases["half"])
    assert code == 1 and "the last row is cut off" in text and "summary.json reports" in text
    code, text = inspect_here(cases["flip"])
    damage = [line for line in text.splitlines() if line.startswith("damage: ")]
    assert code == 1 and len(damage) == 2 and all(": corrupt" in line for line in damage)
    code, text = inspect_here(cases["cut"])
    assert code == 1 and "run.rrd: truncated" in text and "run.mcap: truncated" in text
    code, text = inspect_here(cases["list"])
    assert code == 1 and "holds a JSON list, not a summary object" in text
    code, text = inspect_here(cases["missing"])
    assert code == 1 and "run.mcap: missing" in text
    code, text = inspect_here(not_a_run)
    assert code == 1 and "not a run folder" in text


def test_plot_refuses_damaged_input_in_one_line(recorded, tmp_path, capsys):
    half = tmp_path / "half"
    subprocess.run(["cp", "-r", str(recorded), str(half)], check=True)
    trace = (half / "trace.csv").read_bytes()
    (half / "trace.csv").write_bytes(trace[: len(trace) // 3])
    listed = tmp_path / "listed"
    subprocess.run(["cp", "-r", str(recorded), str(listed)], check=True)
    (listed / "summary.json").write_text("[1, 2, 3]\n")
    for folder in (half, listed, tmp_path):
        assert main(["plot", str(folder)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("twin: error: cannot plot: ")
    assert not (half / "trajectory.png").exists()


def test_plot_into_a_read_only_folder_is_one_line(recorded, monkeypatch, capsys):
    import matplotlib.figure

    def refuse(self, path, *args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", refuse)
    assert main(["plot", str(recorded)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Permission denied" in err[0] and "trajectory.png" in err[0]


def test_a_run_holds_its_folder_until_released(tmp_path):
    scenario = load_scenario(PAPER_MULTI, ["duration_s=1"])
    out = run_folder.prepare_run_dir(scenario, tmp_path / "r")
    errors = []

    def other():
        try:
            claim_folder(out, run_folder.RUN_OUTPUTS, overwrite=True)
        except RunFolderError as error:
            errors.append(error)

    # the same process claiming twice is one claim; another process cannot (see above)
    thread = threading.Thread(target=other)
    thread.start()
    thread.join()
    run_folder.release_run_dir(out)
    assert not errors
    release_folder(out)
