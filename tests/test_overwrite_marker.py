"""``--overwrite`` replaces only a folder a twin command wrote, and only the files it wrote
(issue 27, items 1 and 2, and issue 23's lock file)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from twin.cli import main
from twin.errors import RunFolderError
from twin.paths import DEFAULT_SCENARIO, REPO_ROOT
from twin.recording.folder_claim import (
    LOCK_NAME,
    MARKER_NAME,
    claim_folder,
    held_folders,
    release_folder,
)

from .conftest import PAPER_MULTI

SHORT = ["--set", "duration_s=1", "--no-expect", "--quiet", "--no-record"]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_item1_overwrite_of_a_clone_refuses_and_deletes_nothing(tmp_path, capsys):
    """Item 1: `twin run --out . --overwrite` in a clone: refused (no marker), twin/ intact."""
    clone = tmp_path / "clone"
    clone.mkdir()
    shutil.copytree(REPO_ROOT / "twin", clone / "twin",
                    ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    (clone / "trace.csv").write_text("mine\n")
    (clone / "error.log").write_text("mine\n")
    (clone / "offline").mkdir()
    (clone / "offline" / "notes.txt").write_text("mine\n")
    before = snapshot(clone)
    done = subprocess.run(
        [sys.executable, "-m", "twin.cli", "run", str(PAPER_MULTI), "--out", ".", "--overwrite",
         *SHORT], cwd=clone, capture_output=True, text=True, check=False,
        env={"PYTHONPATH": str(REPO_ROOT), "PATH": "/usr/bin:/bin",
             "PYTHONDONTWRITEBYTECODE": "1"})
    err = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(err) == 1, done.stderr
    assert f"holds no {MARKER_NAME}" in err[0] and "--overwrite" in err[0]
    assert snapshot(clone) == before
    assert not (clone / LOCK_NAME).exists() and not (clone / MARKER_NAME).exists()


def test_item1_overwrite_removes_only_the_listed_files(tmp_path):
    """A run folder: --overwrite removes what the marker lists; a user's file of an output's
    name added later (offline/notes.txt in a folder the run did not create) stays."""
    out = tmp_path / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT]) == 0
    (out / "offline").mkdir()
    (out / "offline" / "notes.txt").write_text("mine")
    (out / "twin").mkdir()
    assert main(["run", str(PAPER_MULTI), "--out", str(out), "--overwrite", *SHORT]) == 0
    assert (out / "offline" / "notes.txt").read_text() == "mine"
    assert (out / "twin").is_dir()  # a folder the run did not create is never removed
    marker = json.loads((out / MARKER_NAME).read_text())
    assert marker["files"] == ["scenario.toml", "summary.json", "trace.csv"]


def test_overwrite_of_another_commands_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT]) == 0
    marker = json.loads((out / MARKER_NAME).read_text())
    marker["command"] = "twin lab"
    (out / MARKER_NAME).write_text(json.dumps(marker))
    before = snapshot(out)
    assert main(["run", str(PAPER_MULTI), "--out", str(out), "--overwrite", *SHORT]) == 2
    line = one_line(capsys)
    assert "was written by `twin lab`, not `twin run`" in line
    assert snapshot(out) == before


def test_the_scenario_file_inside_out_is_refused_not_overwritten(tmp_path, capsys):
    folder = tmp_path / "d"
    folder.mkdir()
    scenario = folder / "scenario.toml"
    scenario.write_text(PAPER_MULTI.read_text())
    before = snapshot(folder)
    assert main(["run", str(scenario), "--out", str(folder), *SHORT]) == 2
    line = one_line(capsys)
    assert "scenario.toml in it is an input of this command" in line
    assert snapshot(folder) == before


def test_a_scenario_of_another_name_inside_out_is_an_input_not_content(tmp_path):
    folder = tmp_path / "d"
    folder.mkdir()
    scenario = folder / "mine.toml"
    scenario.write_text(PAPER_MULTI.read_text())
    assert main(["run", str(scenario), "--out", str(folder), *SHORT]) == 0
    assert main(["run", str(scenario), "--out", str(folder), "--overwrite", *SHORT]) == 0
    assert scenario.read_text() == PAPER_MULTI.read_text()


def test_lock_file_is_removed_when_the_command_finishes(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT]) == 0
    assert not (out / LOCK_NAME).exists()
    assert not held_folders()


def test_a_released_lock_cannot_be_held_twice(tmp_path):
    """The lock file goes at release; a claim that opened the old file retakes the new one."""
    out = tmp_path / "f"
    claim_folder(out, ["a.txt"], command="twin test")
    release_folder(out)
    assert not (out / LOCK_NAME).exists()
    claim_folder(out, ["a.txt"], command="twin test")
    try:
        other = subprocess.run(
            [sys.executable, "-c", "import sys; from pathlib import Path; "
             "from twin.recording.folder_claim import claim_folder; "
             f"claim_folder(Path({str(out)!r}), ['a.txt'], command='twin test')"],
            capture_output=True, text=True, cwd=REPO_ROOT, check=False)
        assert other.returncode != 0 and "is being written by another run" in other.stderr
    finally:
        release_folder(out)


def test_a_killed_command_s_marker_removes_only_its_planned_top_level_files(tmp_path):
    out = tmp_path / "f"
    killed = subprocess.run(
        [sys.executable, "-c", "import os; from pathlib import Path; "
         "from twin.recording.folder_claim import claim_folder; "
         f"out = Path({str(out)!r}); claim_folder(out, ['a.txt', 'sub'], command='twin test'); "
         "(out / 'a.txt').write_text('ours'); (out / 'sub').mkdir(); "
         "(out / 'sub' / 'b.txt').write_text('unknown'); os._exit(9)"],
        cwd=REPO_ROOT, check=False)
    assert killed.returncode == 9
    assert json.loads((out / MARKER_NAME).read_text())["state"] == "writing"
    claim_folder(out, ["a.txt", "sub"], command="twin test", overwrite=True)
    release_folder(out)
    assert not (out / "a.txt").exists()
    assert (out / "sub" / "b.txt").read_text() == "unknown"


SWEEP = """runs = 1
seed = 3
[set]
duration_s = 0.5
[grid]
"controller.kappa" = [0.015, 0.05]
"""


def test_item2_sweep_overwrite_keeps_its_input_and_the_users_notes(tmp_path, capsys):
    """Item 2: `twin sweep d/sweep.toml --out d --overwrite` keeps d/sweep.toml and
    d/runs/notes.txt, and replaces the sweep."""
    folder = tmp_path / "d"
    folder.mkdir()
    sweep = folder / "sweep.toml"
    sweep.write_text(f'base = "{DEFAULT_SCENARIO}"\n' + SWEEP)
    args = ["sweep", str(sweep), "--out", str(folder), "--workers", "1", "--quiet", "--record"]
    assert main(args) in (0, 1)
    assert (folder / "runs" / "run-000001" / "summary.json").exists()
    (folder / "runs" / "notes.txt").write_text("mine")
    text = sweep.read_text()
    assert main([*args, "--overwrite"]) in (0, 1), capsys.readouterr().err
    assert sweep.read_text() == text
    assert (folder / "runs" / "notes.txt").read_text() == "mine"
    assert (folder / "results.csv").exists()
    assert (folder / "runs" / "run-000001" / "summary.json").exists()
    marker = json.loads((folder / MARKER_NAME).read_text())
    assert marker["command"] == "twin sweep" and "sweep.toml" not in marker["files"]
    assert "runs/run-000000" in marker["nested"]
    # without --record this time: the earlier recorded runs go, the notes stay
    assert main([*args[:-1], "--overwrite"]) in (0, 1)
    assert sorted(p.name for p in (folder / "runs").iterdir()) == ["notes.txt"]


def test_sweep_overwrite_of_a_run_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), *SHORT]) == 0
    before = snapshot(out)
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'base = "{DEFAULT_SCENARIO}"\n' + SWEEP)
    assert main(["sweep", str(sweep), "--out", str(out), "--overwrite", "--quiet"]) == 2
    assert "not `twin sweep`" in one_line(capsys)
    assert snapshot(out) == before


def test_claim_refusal_leaves_no_lock_and_no_marker(tmp_path):
    out = tmp_path / "f"
    out.mkdir()
    (out / "x").write_text("mine")
    with pytest.raises(RunFolderError, match="is not empty"):
        claim_folder(out, ["x"], command="twin test")
    assert sorted(p.name for p in out.iterdir()) == ["x"]
