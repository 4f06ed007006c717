"""The CLI's one top-level handler and SIGTERM (issue 17, cases 7 and 10): a user's or the
environment's mistake is one line and exit 2, a bug is one line, exit 3 and a log file, and
SIGTERM does what Ctrl-C does for run, sweep (test_sweep_safety), serve and lab."""

from __future__ import annotations

import errno
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twin.cli import main
from twin.cli.run import format_summary
from twin.paths import REPO_ROOT

from .conftest import PAPER_MULTI
from .test_crash_safety import wait_for_rows

TWIN = [sys.executable, "-m", "twin.cli"]


def test_an_internal_error_is_one_line_exit_3_and_a_log(tmp_path, monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug deep inside")

    monkeypatch.setattr("twin.cli.run.execute", broken)
    out = tmp_path / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert err[0].startswith("twin: internal error: ZeroDivisionError: a bug deep inside")
    log = out / "error.log"
    assert f"(details in {log})" in err[0]
    text = log.read_text()
    assert "Traceback (most recent call last)" in text and "ZeroDivisionError" in text


def test_an_internal_error_outside_a_run_folder_logs_under_logs(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr("twin.cli.crash.LOGS_DIR", tmp_path)

    def broken(args):
        raise KeyError("min_hull_range_m")

    monkeypatch.setattr("twin.cli.inspect.find_damage", lambda path: broken(None))
    assert main(["inspect", str(tmp_path)]) == 3
    err = capsys.readouterr().err
    assert "KeyError" in err and str(tmp_path / "errors") in err
    assert len(list((tmp_path / "errors").glob("twin-*.log"))) == 1


def test_an_environment_error_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "x.png"))

    monkeypatch.setattr("twin.cli.run.execute", refuse)
    assert main(["run", str(PAPER_MULTI), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"twin: error: {tmp_path / 'x.png'}: Permission denied"]


def test_summary_printer_survives_a_run_that_never_started(tmp_path):
    # twin lab with QTM unreachable or a wrong --body: the summary holds no figures
    summary = {"scenario": "s", "seed": 1, "status": "error",
               "error": "cannot connect to QTM at 127.0.0.1:1", "expectations": []}
    text = format_summary(summary, tmp_path, True)
    assert "cannot connect to QTM" in text and "n/a of the body's rim" in text
    assert "safe: n/a" in text and "convergence n/a" in text


def test_twin_lab_with_qtm_unreachable_is_one_line_exit_2_not_a_traceback(tmp_path):
    done = subprocess.run([*TWIN, "lab", "--qtm", "127.0.0.1:1", "--robot", "127.0.0.1:1",
                           "--set", "duration_s=1", "--no-record", "--out", str(tmp_path / "l")],
                          capture_output=True, text=True, cwd=REPO_ROOT, timeout=60, check=False)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "cannot connect to QTM" in done.stderr
    assert not (tmp_path / "l").exists()  # the run never started: no folder, no summary


def test_sigterm_of_twin_run_is_ctrl_c(tmp_path):
    out = tmp_path / "run"
    process = subprocess.Popen([*TWIN, "run", str(PAPER_MULTI), "--set", "duration_s=900",
                                "--out", str(out), "--no-expect", "--quiet", "--engine",
                                "python"], cwd=REPO_ROOT, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_rows(out / "trace.csv", rows=500)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130 and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error" and "interrupted" in summary["error"]


def _serve(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run([*TWIN, "serve", *args], capture_output=True, text=True,
                          cwd=REPO_ROOT, timeout=timeout, check=False)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--qtm-port", "99999"], "--qtm-port = 99999: must be a TCP port"),
        (["--robot-timeout-ms", "-5"], "--robot-timeout-ms = -5: must be in 1..60000"),
        (["--robot-timeout-ms", "0"], "cannot be switched off"),
        (["--host", "no-such-host.invalid", "--qtm-port", "0", "--robot-port", "0"],
         "cannot listen there"),
        (["--host", "192.0.2.1", "--qtm-port", "0", "--robot-port", "0"], "cannot listen"),
        (["--truth", "/proc/x/truth.csv"], "--truth = '/proc/x/truth.csv': cannot be written"),
    ],
)
def test_serve_mistakes_are_one_line_exit_2(args, words):
    done = _serve(*args)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and words in lines[0], done.stderr


def test_serve_on_a_port_in_use_is_one_line_exit_2():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        done = _serve("--qtm-port", str(port), "--robot-port", "0")
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "address already in use" in lines[0].lower()


def test_serve_refuses_to_replace_a_truth_file(tmp_path):
    truth = tmp_path / "truth.csv"
    truth.write_text("mine\n")
    done = _serve("--truth", str(truth))
    assert done.returncode == 2 and "--overwrite" in done.stderr
    assert truth.read_text() == "mine\n"


def test_sigterm_of_twin_serve_keeps_the_ground_truth(tmp_path):
    truth = tmp_path / "twin" / "truth.csv"
    process = subprocess.Popen([*TWIN, "serve", "--qtm-port", "0", "--robot-port", "0",
                                "--start", "now", "--truth", str(truth), "--quiet"],
                               cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        assert process.stdout.readline().startswith("twin serve: ready")
        time.sleep(1.0)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130 and "Traceback" not in err
    rows = truth.read_text().splitlines()
    assert rows[0].startswith("t_s,") and len(rows) > 20
    report = json.loads((truth.parent / "serve.json").read_text())
    assert report["frames_published"] == len(rows) - 1


def test_crash_log_goes_to_a_temporary_folder_when_logs_cannot_be_written(monkeypatch):
    from twin.cli import crash

    monkeypatch.setattr(crash, "LOGS_DIR", Path("/proc/none"))
    where = crash.write_crash_log(RuntimeError("x"), ["run"])
    assert Path(where).read_text().startswith("twin run")
    Path(where).unlink()


def test_an_argparse_refusal_is_one_line_with_a_hint_to_help(capsys):
    """Issue 27 item 18: argparse's usage block before its error becomes one line.
    (``twin.cli._Parser.error`` calls ``one_line_error``; here a parser of the same kind.)"""
    import argparse

    from twin.cli.parse_error import one_line_error

    class OneLine(argparse.ArgumentParser):
        def error(self, message):
            one_line_error(self, message)

    parser = OneLine(prog="twin serve")
    parser.add_argument("--qtm-port", type=int)
    parser.add_argument("--robot-server", choices=("python", "c"))
    for argv in (["--qtm-port", "x"], ["--robot-server", "rust"], ["--nope"]):
        with pytest.raises(SystemExit) as info:
            parser.parse_args(argv)
        assert info.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("twin serve: error: ")
        assert err[0].endswith("(see `twin serve --help`)")


def test_serve_refuses_an_empty_host(capsys):
    """Issue 27 item 18: `--host ''` would bind every interface."""
    with pytest.raises(SystemExit) as info:  # argparse's refusal
        main(["serve", "--host", ""])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "would bind every interface: give 0.0.0.0" in err


def test_serve_with_a_robot_port_in_use_is_one_line(capsys):
    """Issue 27 item 18: `twin serve --robot-server c --robot-port <in use>`: one line, exit 2,
    nothing started."""
    with socket.socket() as busy:
        busy.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        code = main(["serve", "--robot-server", "c", "--robot-port", str(port),
                     "--qtm-port", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0] == (f"twin: error: --robot-port = '127.0.0.1:{port}': cannot listen there: "
                      "Address already in use")
