"""``twin inspect`` decodes what it calls whole, checks the trace's time and that the summary
agrees with the trace, and calls flipped bytes in run.rrd corrupt (issue 27, item 12)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from twin.cli import main
from twin.paths import REPO_ROOT
from twin.recording.damage import find_damage

from .conftest import PAPER_MULTI


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("inspect") / "run"
    assert main(["run", str(PAPER_MULTI), "--out", str(out), "--set", "duration_s=2",
                 "--no-expect", "--quiet"]) == 0
    return out


def copy(recorded: Path, tmp_path: Path, name: str = "copy") -> Path:
    target = tmp_path / name
    shutil.copytree(recorded, target)
    return target


def damage_lines(stdout: str) -> list[str]:
    return [line for line in stdout.splitlines() if line.startswith("damage: ")]


def inspect(folder: Path) -> tuple[int, list[str]]:
    """The real ``twin inspect`` command: its exit status and its damage lines."""
    done = subprocess.run([sys.executable, "-m", "twin.cli", "inspect", str(folder)],
                          capture_output=True, text=True, cwd=REPO_ROOT, check=False)
    assert "Traceback" not in done.stderr and "panicked" not in done.stderr
    return done.returncode, damage_lines(done.stdout)


def inspect_here(folder: Path, capfd: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    """The same entry function in this process (its imports paid once); ``capfd`` takes what
    reaches the file descriptors too (the rerun decoder's own messages)."""
    code = main(["inspect", str(folder)])
    out, err = capfd.readouterr()
    assert "Traceback" not in err and "panicked" not in err
    return code, damage_lines(out)


def test_the_whole_run_is_whole(recorded):
    assert find_damage(recorded) == []


def test_mcap_with_flipped_schema_bytes_is_corrupt(recorded, tmp_path):
    folder = copy(recorded, tmp_path)
    data = bytearray((folder / "run.mcap").read_bytes())
    name = b"khepera_twin.Metrics"
    at = data.find(name)
    assert at > 0
    while at >= 0:  # every copy of the schema record (summary section included)
        for i in range(at + len(name) + 8, at + len(name) + 40):
            data[i] ^= 0xA5
        at = data.find(name, at + 1)
    (folder / "run.mcap").write_bytes(bytes(data))
    code, damage = inspect(folder)
    assert code == 1 and any("run.mcap: corrupt" in d for d in damage), damage


@pytest.mark.parametrize("how", ["shuffled", "duplicated"])
def test_trace_rows_shuffled_or_duplicated_are_damage(recorded, tmp_path, capfd, how):
    folder = copy(recorded, tmp_path)
    lines = (folder / "trace.csv").read_text().splitlines(keepends=True)
    if how == "shuffled":
        lines[10], lines[11] = lines[11], lines[10]
    else:
        lines.insert(20, lines[20])
    (folder / "trace.csv").write_text("".join(lines))
    code, damage = inspect_here(folder, capfd)
    assert code == 1
    assert any("the time must strictly increase" in d for d in damage), damage


def test_summary_ticks_that_disagree_with_the_trace_are_damage(recorded, tmp_path, capfd):
    folder = copy(recorded, tmp_path)
    summary = json.loads((folder / "summary.json").read_text())
    summary["ticks"] -= 7
    (folder / "summary.json").write_text(json.dumps(summary))
    code, damage = inspect_here(folder, capfd)
    assert code == 1 and any("summary.json reports" in d and "disagree" in d for d in damage)


def test_summary_min_range_above_the_trace_s_is_damage(recorded, tmp_path):
    folder = copy(recorded, tmp_path)
    summary = json.loads((folder / "summary.json").read_text())
    summary["min_range_m"] += 0.05
    (folder / "summary.json").write_text(json.dumps(summary))
    assert any("min_range_m" in d and "disagree" in d for d in find_damage(folder))


def test_flipped_bytes_in_run_rrd_are_corrupt_not_truncated(recorded, tmp_path, capfd):
    size = (recorded / "run.rrd").stat().st_size
    for k, fraction in enumerate((0.1, 0.3, 0.45, 0.6, 0.9)):
        folder = copy(recorded, tmp_path, f"flip{k}")
        data = bytearray((folder / "run.rrd").read_bytes())
        data[int(size * fraction)] ^= 0x5A
        (folder / "run.rrd").write_bytes(bytes(data))
        code, damage = inspect_here(folder, capfd)
        rrd = [d for d in damage if "run.rrd" in d]
        assert code == 1 and rrd and all(": corrupt" in d for d in rrd), (fraction, damage)
        assert not any("truncated" in d for d in rrd)


def test_a_cut_rrd_is_still_truncated(recorded, tmp_path):
    folder = copy(recorded, tmp_path)
    data = (folder / "run.rrd").read_bytes()
    (folder / "run.rrd").write_bytes(data[: len(data) // 2])
    code, damage = inspect(folder)
    assert code == 1 and any("run.rrd: truncated" in d for d in damage)
