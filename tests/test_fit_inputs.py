"""``twin replay`` / ``twin calibrate`` on damaged or unusual lab runs, and what they write
(issue 27 items 3, 10, 13, 17; issue 22's replay horizons and validation): one clear line and
exit 2 before any work, or a result that says what it skipped; nothing an input holds is
overwritten."""

from __future__ import annotations

import json
import shutil

import pytest

from twin.cli import main

from .fit_fixtures import simulated_run, write_lab_folder


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A 4 s simulated lab run folder (offline: no real time)."""
    return write_lab_folder(simulated_run(1, duration_s=4.0), tmp_path_factory.mktemp("lab") /
                            "run")


@pytest.fixture
def copy(lab, tmp_path):
    def make(name="run"):
        return shutil.copytree(lab, tmp_path / name)
    return make


def _edit(path, transform):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(transform(lines)) + "\n")


@pytest.mark.parametrize(("name", "transform", "message"), [
    ("ticks.csv", lambda ls: [*ls[:10], "hello,world", *ls[10:]], "line 11: 8 fields expected"),
    ("ticks.csv", lambda ls: [*ls[:10], ls[10].replace(ls[10].split(",")[5], "99999"),
                              *ls[11:]], "rows must be in time order"),
    ("ticks.csv", lambda ls: [*ls[:-1], ls[-1].replace(ls[-1].split(",")[5], "99999")],
     "send_s = 99999 s: after the run's duration_s"),
    ("ticks.csv", lambda ls: [ls[0], *ls[1:][::-1]], "rows must be in time order"),
    ("frames.csv", lambda ls: [ls[0], *ls[1:][::-1]], "rows must be in time order"),
    ("wheels.csv", lambda ls: ls[:1], "0 E readings: a replay needs at least 2"),
    ("frames.csv", lambda ls: ls[:1], "0 valid frames since the start"),
    ("wheels.csv", lambda ls: [*ls[:5], ls[5].replace(ls[5].split(",")[2], "x"), *ls[6:]],
     "left_units = 'x': must be a number"),
])
def test_a_damaged_log_is_refused_with_its_line(copy, capsys, name, transform, message):
    run = copy()
    _edit(run / name, transform)
    assert main(["replay", str(run)]) == 2
    err = capsys.readouterr().err
    assert message in err and name in err and err.count("\n") == 1
    assert not (run / "replay").exists()  # refused before any work


@pytest.mark.parametrize("value", ["0.05", "1e-9", "0.1", "1,1"])
def test_horizons_a_segment_cannot_hold_are_refused(lab, capsys, value):
    assert main(["replay", str(lab), "--horizons", value]) == 2
    assert "--horizons" in capsys.readouterr().err


def test_the_default_horizons_skip_what_the_run_does_not_support_and_say_so(copy, capsys):
    run = copy()
    assert main(["replay", str(run)]) == 0
    out = capsys.readouterr().out
    report = json.loads((run / "replay" / "replay.json").read_text())
    assert set(report["horizons"]) == {"1", "2"}
    assert set(report["skipped_horizons"]) == {"5"}
    assert "5  skipped: no 5 s segment" in out


def test_a_run_supporting_no_horizon_exits_2(lab, capsys):
    assert main(["replay", str(lab), "--horizons", "5,10", "--out", str(lab.parent / "x")]) == 2
    assert "holds no replay segment for any of them" in capsys.readouterr().err
    assert not (lab.parent / "x").exists()


def test_the_same_run_twice_is_refused_by_content(copy, capsys, tmp_path):
    a, b = copy("a"), copy("b")
    out = tmp_path / "fit.toml"
    assert main(["calibrate", str(a), str(b), "--params", "link.latency_s", "--out",
                 str(out)]) == 2
    assert "the same run as" in capsys.readouterr().err
    assert main(["calibrate", str(a), "--validate", str(b), "--params", "link.latency_s",
                 "--out", str(out)]) == 2
    assert "the same run as" in capsys.readouterr().err and not out.exists()


def test_calibrate_checks_every_file_it_writes_and_never_an_input(copy, capsys, tmp_path):
    run = copy()
    mine = tmp_path / "fit.json"
    mine.write_text("mine\n")
    assert main(["calibrate", str(run), "--params", "link.latency_s", "--out",
                 str(tmp_path / "fit.toml")]) == 2
    assert "fit.json exists" in capsys.readouterr().err and mine.read_text() == "mine\n"
    scenario = (run / "scenario.toml").read_text()
    assert main(["calibrate", str(run), "--params", "link.latency_s", "--out",
                 str(run / "scenario.toml"), "--overwrite"]) == 2
    assert "an input of this command" in capsys.readouterr().err
    assert (run / "scenario.toml").read_text() == scenario
    given = tmp_path / "prior.toml"  # an --overrides file is an input as well
    given.write_text('[link]\nlatency_s = 0.02\n')
    assert main(["calibrate", str(run), "--params", "link.latency_s", "--overrides", str(given),
                 "--out", str(given), "--overwrite"]) == 2
    assert "an input of this command" in capsys.readouterr().err
    assert given.read_text() == '[link]\nlatency_s = 0.02\n'


def test_one_run_is_validated_on_its_held_out_part_and_says_so(copy, capsys, tmp_path):
    run = copy()
    out = tmp_path / "fit.toml"
    assert main(["calibrate", str(run), "--params", "link.latency_s", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "the last 30% of each run is held out" in printed
    report = json.loads(out.with_suffix(".json").read_text())
    held = report["validation"]
    assert held["hold_out"] == 0.3 and held["runs"][0]["segments"] >= 1
    assert held["runs"][0]["run"].endswith("[0.7, 1]")
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert report["profiles"]["link.latency_s"]["second_minima"] == []
