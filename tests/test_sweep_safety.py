"""Sweeps: --out never reused by accident, --resume refuses a different sweep, names cannot
escape the output root, sizes are bounded by arithmetic, workers die with their parent (issue
17, cases 1, 2, 3, 5, 6, 11)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.polling import poll_until
from twin.cli import main
from twin.errors import SweepError
from twin.paths import DEFAULT_SCENARIO, REPO_ROOT
from twin.sweeps.spec import MAX_RUNS, load_sweep

from .test_crash_safety import children, wait_gone

BODY = """runs = 2
seed = 3
[set]
duration_s = 1.0
[grid]
"controller.kappa" = [0.015, 0.05]
[random]
"robot.range_m" = [0.9, 1.4]
"""


def write(folder: Path, body: str, base: Path = DEFAULT_SCENARIO, name: str = "s.toml") -> Path:
    path = folder / name
    path.write_text(f'base = "{base}"\n' + body, encoding="utf-8")
    return path


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".twin.lock"}


@pytest.fixture(scope="module")
def started(tmp_path_factory) -> tuple[Path, Path]:
    """A finished sweep of 4 runs on a private copy of the base scenario."""
    folder = tmp_path_factory.mktemp("sweep")
    base = folder / "base.toml"
    base.write_text(DEFAULT_SCENARIO.read_text())
    out = folder / "out"
    assert main(["sweep", str(write(folder, BODY, base)), "--out", str(out), "--workers", "1",
                 "--quiet"]) in (0, 1)
    return folder, out


def test_sweep_out_non_empty_without_resume_is_refused(started, capsys):
    folder, out = started
    before = snapshot(out)
    assert main(["sweep", str(folder / "s.toml"), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "is not empty" in err and "--resume" in err and "--overwrite" in err
    assert snapshot(out) == before


@pytest.mark.parametrize(
    ("change", "named"),
    [
        (lambda body: body.replace("seed = 3", "seed = 4"), "--resume = 'seed'"),
        (lambda body: body.replace("runs = 2", "runs = 3"), "--resume = 'runs'"),
        (lambda body: body.replace("duration_s = 1.0", "duration_s = 1.5"),
         "--resume = 'set.duration_s'"),
        (lambda body: body.replace("0.015, 0.05", "0.015, 0.06"), "--resume = 'grid.controller"),
        (lambda body: body.replace("[0.9, 1.4]", "[0.9, 1.5]"), "--resume = 'random.robot"),
    ],
)
def test_resume_refuses_a_changed_sweep_naming_the_change(started, tmp_path, capsys, change,
                                                         named):
    folder, out = started
    before = snapshot(out)
    sweep = write(tmp_path, change(BODY), folder / "base.toml")
    assert main(["sweep", str(sweep), "--out", str(out), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0] and "when" in err[0]
    assert snapshot(out) == before


def test_resume_refuses_a_changed_base_scenario(started, tmp_path, capsys):
    folder, out = started
    before = snapshot(out)
    other = tmp_path / "base.toml"
    other.write_text((folder / "base.toml").read_text().replace("safety_m = 0.4",
                                                                 "safety_m = 0.35"))
    assert "safety_m = 0.35" in other.read_text()
    sweep = write(tmp_path, BODY, other)
    assert main(["sweep", str(sweep), "--out", str(out), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "base scenario circles.safety_m" in err and "0.4" in err and "0.35" in err
    assert snapshot(out) == before


def test_resume_of_the_same_sweep_from_elsewhere_adds_nothing(started, tmp_path):
    folder, out = started
    results = (out / "results.csv").read_bytes()
    moved = tmp_path / "base.toml"
    moved.write_text("# a comment\n" + (folder / "base.toml").read_text())
    assert main(["sweep", str(write(tmp_path, BODY, moved)), "--out", str(out), "--resume",
                 "--quiet"]) in (0, 1)
    assert (out / "results.csv").read_bytes() == results


def test_overwrite_replaces_the_sweep_and_keeps_other_files(tmp_path):
    out = tmp_path / "out"
    sweep = write(tmp_path, BODY.replace("runs = 2", "runs = 1"))
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) in (0, 1)
    (out / "mine.txt").write_text("keep")
    assert main(["sweep", str(sweep), "--out", str(out), "--overwrite", "--resume"]) == 2
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--overwrite",
                 "--quiet"]) in (0, 1)
    assert (out / "mine.txt").read_text() == "keep"
    assert (out / "results.csv").read_text().count("\n") == 3


@pytest.mark.parametrize("name", ["../../X", "/tmp/abs", "..", "a/b"])
def test_sweep_names_cannot_escape_the_output_root(tmp_path, name):
    with pytest.raises(SweepError) as info:
        load_sweep(write(tmp_path, f'name = "{name}"\n' + BODY))
    assert info.value.key == "name" and "folder name" in info.value.rule


def test_base_that_is_a_folder_says_so(tmp_path):
    with pytest.raises(SweepError, match="is a folder"):
        load_sweep(write(tmp_path, BODY, base=tmp_path))


@pytest.mark.parametrize(
    ("body", "key"),
    [
        ("runs = 100000000000000000\n[random]\n\"robot.range_m\" = [0.9, 1.4]\n", "runs"),
        ("runs = 1000000000\n[random]\n\"robot.range_m\" = [0.9, 1.4]\n", "runs"),
        ("runs = 1000000\n[grid]\n\"controller.kappa\" = [0.01, 0.02]\n[random]\n"
         "\"robot.range_m\" = [0.9, 1.4]\n", "runs"),
        ("runs = 50000\n[grid]\n\"controller.kappa\" = [0.01, 0.02, 0.03]\n[random]\n"
         "\"robot.range_m\" = [0.9, 1.4]\n", "runs"),
    ],
)
def test_sweep_sizes_are_refused_by_arithmetic(tmp_path, capsys, body, key):
    out = tmp_path / "out"
    start = time.perf_counter()
    assert main(["sweep", str(write(tmp_path, body)), "--out", str(out)]) == 2
    elapsed = time.perf_counter() - start
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"twin: error: {key} = ")
    assert str(MAX_RUNS) in err[0] and elapsed < 5.0 and not out.exists()


def test_a_grid_too_large_names_its_key(tmp_path):
    values = ", ".join(str(0.01 + i * 1e-6) for i in range(20_000))
    with pytest.raises(SweepError) as info:
        load_sweep(write(tmp_path, f'[grid]\n"controller.kappa" = [{values}]\n'))
    assert info.value.key == "grid.controller.kappa" and "at most 10000" in info.value.rule


def test_non_utf8_sweep_file_is_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_bytes(b'base = "x\xff"\n')
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not UTF-8" in err[0]


def test_sigkill_of_a_sweep_leaves_no_worker_running(tmp_path):
    sweep = write(tmp_path, BODY.replace("runs = 2", "runs = 40").replace(
        "duration_s = 1.0", "duration_s = 30.0"))
    process = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", "sweep", str(sweep), "--out", str(tmp_path / "o"),
         "--workers", "2", "--quiet"], cwd=REPO_ROOT, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        poll_until(lambda: len(children(process.pid)) >= 2, 60, "the sweep's 2 workers",
                   every_s=0.2)
        time.sleep(1.0)  # the workers are running their first runs
        kids = children(process.pid)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    for pid in kids:
        wait_gone(pid, timeout_s=20)


def test_sigterm_of_a_sweep_is_ctrl_c(tmp_path):
    # 400 runs of 30 s (tens of seconds of work): never done before the signal, however slowly
    # this test's own process is woken (400 runs of 1 s once finished first, under load)
    sweep = write(tmp_path, BODY.replace("runs = 2", "runs = 200").replace("duration_s = 1.0",
                                                                          "duration_s = 30.0"))
    out = tmp_path / "o"
    process = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", "sweep", str(sweep), "--out", str(out), "--workers",
         "1", "--quiet"], cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True)
    results = out / "results.csv"
    poll_until(lambda: results.exists() and results.read_text().count("\n") >= 3, 60,
               "two rows in results.csv", every_s=0.1)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "continue with --resume" in err and "Traceback" not in err
    assert (out / "sweep.json").exists()


def test_a_folder_from_before_identity_files_resumes_with_a_note(tmp_path, capsys):
    sweep = write(tmp_path, BODY.replace("runs = 2", "runs = 1"))
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]) in (0, 1)
    (out / "sweep-identity.json").unlink()
    results = (out / "results.csv").read_bytes()
    capsys.readouterr()
    assert main(["sweep", str(sweep), "--out", str(out), "--resume", "--quiet"]) in (0, 1)
    assert "an older sweep" in capsys.readouterr().err
    assert (out / "results.csv").read_bytes() == results
    assert (out / "sweep-identity.json").exists()


def test_a_refused_resume_writes_no_identity_into_the_other_folder(tmp_path):
    out = tmp_path / "out"
    first = write(tmp_path, BODY.replace("runs = 2", "runs = 1"), name="a.toml")
    assert main(["sweep", str(first), "--out", str(out), "--workers", "1", "--quiet"]) in (0, 1)
    (out / "sweep-identity.json").unlink()
    before = snapshot(out)
    other = write(tmp_path, BODY.replace("seed = 3", "seed = 9"), name="b.toml")
    assert main(["sweep", str(other), "--out", str(out), "--resume", "--quiet"]) == 2
    assert snapshot(out) == before


def _report_sigint_handler(queue) -> None:
    queue.put(repr(signal.getsignal(signal.SIGINT)))


@pytest.mark.parametrize("inside", [False, True])
def test_workers_are_born_ignoring_ctrl_c(inside):
    """A worker spawned by the sweep pool ignores SIGINT before it has imported anything (a
    Ctrl-C while it was still importing printed a traceback); outside the block a spawned child
    gets Python's KeyboardInterrupt handler, and the parent's own handler is restored."""
    import multiprocessing

    from twin.sweeps.executors import children_ignore_sigint

    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    child = context.Process(target=_report_sigint_handler, args=(queue,))
    before = signal.getsignal(signal.SIGINT)
    if inside:
        with children_ignore_sigint():
            child.start()
    else:
        child.start()
    seen = queue.get(timeout=60)
    child.join(timeout=60)
    assert seen == (repr(signal.SIG_IGN) if inside else repr(signal.default_int_handler))
    assert signal.getsignal(signal.SIGINT) is before
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())


def test_a_sigint_handler_set_outside_python_is_left_alone_and_the_mask_restored(monkeypatch):
    """``signal.getsignal`` gives None for a handler not set from Python: it cannot be put back,
    so the block leaves it alone; the thread's mask is what it was after the block either way
    (a mask left blocked is inherited by every process started later)."""
    from twin.sweeps import executors

    monkeypatch.setattr(executors.signal, "getsignal", lambda number: None)
    set_calls = []
    monkeypatch.setattr(executors.signal, "signal", lambda *args: set_calls.append(args))
    with executors.children_ignore_sigint():
        assert signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set())
    assert set_calls == []
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())
