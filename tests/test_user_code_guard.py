"""A user's code (law, constructor, reset, certify) under the twin's own rule (issue 27, items 7,
15, and the forking law of 18): exit, BaseException, GeneratorExit -> status "error", a summary
naming the law and what it did, exit 1 (2 before the first tick), no traceback."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from .law_fixtures import TWIN, env_with, write_scenario

BAD_LAWS = '''
import os
import sys


def exit0(m):
    sys.exit(0)


def exit7(m):
    sys.exit(7)


def base(m):
    raise BaseException("deep")


def genexit(m):
    raise GeneratorExit()


def later(m):
    if m.t_s > 0.5:
        sys.exit(3)
    return 0.0


def forks(m):
    if m.t_s > 0.3 and not getattr(forks, "done", False):
        forks.done = True
        os.fork()
    return -0.6


class BadInit:
    def __init__(self, params, context):
        raise RuntimeError("cannot start")

    def reset(self):
        pass

    def __call__(self, m):
        return 0.0


class ExitInit(BadInit):
    def __init__(self, params, context):
        sys.exit(4)


class ExitReset(BadInit):
    def __init__(self, params, context):
        pass

    def reset(self):
        sys.exit(5)
'''

CERTIFY_EXIT = '''
import sys


def law(m):
    return -0.6


def certify(scenario):
    sys.exit(0)
'''


@pytest.fixture
def folder(tmp_path) -> Path:
    laws = tmp_path / "laws"
    laws.mkdir()
    (laws / "badlaw.py").write_text(BAD_LAWS, encoding="utf-8")
    (laws / "certexit.py").write_text(CERTIFY_EXIT, encoding="utf-8")
    return laws


def twin(args, folder, timeout_s=120):
    return subprocess.run([*TWIN, *args], capture_output=True, text=True, timeout=timeout_s,
                          env=env_with(folder))


@pytest.mark.parametrize(("law", "did"), [
    ("exit0", "called sys.exit(0)"),
    ("exit7", "called sys.exit(7)"),
    ("base", "raised BaseException: deep"),
    ("genexit", "raised GeneratorExit"),
    ("later", "called sys.exit(3)"),
])
def test_a_law_that_exits_or_raises_ends_the_run_in_error(tmp_path, folder, law, did):
    out = tmp_path / "out"
    done = twin(["run", str(write_scenario(tmp_path, law=f"badlaw:{law}", params="",
                                           duration_s=1.0)), "--out", str(out), "--no-record"],
                folder)
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error"
    assert f"law 'badlaw:{law}'" in summary["error"] and did in summary["error"]
    assert f"badlaw:{law}" in done.stderr and did in done.stderr
    assert (out / "trace.csv").exists()


@pytest.mark.parametrize(("law", "did"), [
    ("BadInit", "raised RuntimeError: cannot start"),
    ("ExitInit", "called sys.exit(4)"),
    ("ExitReset", "reset() called sys.exit(5)"),
])
def test_a_law_that_fails_before_the_first_tick_is_exit_2_one_line(tmp_path, folder, law, did):
    out = tmp_path / "out"
    done = twin(["run", str(write_scenario(tmp_path, law=f"badlaw:{law}", params="")), "--out",
                 str(out)], folder)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert "internal error" not in lines[0]
    assert lines[0].startswith("twin: error: controller.law = 'badlaw:") and did in lines[0]
    assert not out.exists()


@pytest.mark.parametrize(("ref", "said"), [
    ("builtins:id", "built-in or C function"),
    ("builtins:len", "built-in or C function"),
    ("builtins:dict", "built-in or C class"),
    ("math:sqrt", "built-in or C function"),
    ("os.path:join", "of the standard library"),
])
def test_a_reference_to_a_builtin_or_library_function_is_refused(tmp_path, folder, ref, said):
    done = twin(["check", str(write_scenario(tmp_path, law=ref, params=""))], folder)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert f"controller.law = {ref!r}" in lines[0] and said in lines[0]


def test_certify_that_exits_is_not_certified(tmp_path, folder):
    done = twin(["check", str(write_scenario(tmp_path, law="certexit:law", params=""))], folder)
    assert done.returncode == 1, done.stderr
    assert "NOT CERTIFIED" in done.stdout and "called sys.exit(0)" in done.stdout
    assert "Traceback" not in done.stderr


def test_certify_that_exits_leaves_the_run_its_summary(tmp_path, folder):
    out = tmp_path / "out"
    done = twin(["run", str(write_scenario(tmp_path, law="certexit:law", params="",
                                           duration_s=1.0)), "--out", str(out), "--no-record",
                 "--no-expect"], folder)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["certificate"]["certified"] is False
    assert "called sys.exit(0)" in summary["certificate"]["error"]


def test_a_sweep_of_exiting_laws_records_error_rows_and_goes_on(tmp_path, folder):
    base = write_scenario(tmp_path, law="badlaw:later", params="", duration_s=1.0)
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'base = "{base}"\n[grid]\n"robot.range_m" = [0.9, 1.2, 1.5]\n')
    out = tmp_path / "sweep"
    done = twin(["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"], folder)
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 4
    sweep_json = json.loads((out / "sweep.json").read_text())
    assert sweep_json["failed_runs"] == 3 and sweep_json["runs"] == 3
    assert all("called sys.exit(3)" in row for row in rows[1:])


def test_a_forking_law_is_flagged_and_its_child_writes_nothing(tmp_path, folder):
    out = tmp_path / "out"
    done = twin(["run", str(write_scenario(tmp_path, law="badlaw:forks", params="",
                                           duration_s=1.0)), "--out", str(out), "--no-record",
                 "--recorder", "inline"], folder)
    assert done.returncode == 1, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error" and "forked a child process" in summary["error"]
    assert done.stderr.count("badlaw:forks") == 1  # one process reported, not two
