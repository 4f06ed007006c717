"""``twin replay`` / ``twin calibrate`` / ``--overrides``: bad input exits 2 with the reason."""

from __future__ import annotations

import pytest

from twin.cli import build_parser, main
from twin.fit.calibrate import parse_params
from twin.scenario import load_scenario

from .conftest import PAPER_MULTI


def test_overrides_files_come_before_set_in_the_order_given(tmp_path):
    first = tmp_path / "a.toml"
    first.write_text('duration_s = 7.0\n[link]\nlatency_s = 0.035\n[robot_model]\n'
                     'wheel_radius_m = 0.0206\n')
    second = tmp_path / "b.toml"
    second.write_text("[link]\nlatency_s = 0.04\n[mocap]\nblackouts_s = [[1.0, 1.5]]\n")
    args = build_parser("run").parse_args(
        ["run", "--set", "link.latency_s=0.02", "--overrides", str(first), "--overrides",
         str(second), "--set", "robot_model.axle_track_m=0.11"])
    assert [item.split("=")[0] for item in args.overrides] == [
        "duration_s", "link.latency_s", "robot_model.wheel_radius_m", "link.latency_s",
        "mocap.blackouts_s", "link.latency_s", "robot_model.axle_track_m"]
    assert args.overrides[1] == "link.latency_s=0.035"
    scenario = load_scenario(PAPER_MULTI, args.overrides)
    assert scenario.link.latency_s == 0.02  # --set wins
    assert scenario.robot_model.wheel_radius_m == 0.0206
    assert scenario.mocap.blackouts_s == ((1.0, 1.5),)


def test_a_bad_overrides_file_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["check", "--overrides", str(tmp_path / "none.toml")])
    assert info.value.code == 2
    assert "--overrides" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot_model]\nwheel_radius_m = 0.5\n")
    assert main(["check", "--overrides", str(bad)]) == 2
    assert "robot_model.wheel_radius_m = 0.5: must be in [0.015, 0.03]" in capsys.readouterr().err


def test_replay_refuses_what_is_not_a_lab_run(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nothing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    (tmp_path / "scenario.toml").write_text(PAPER_MULTI.read_text())
    assert main(["replay", str(tmp_path)]) == 2
    assert "ticks.csv: missing" in capsys.readouterr().err
    assert main(["replay", str(tmp_path), "--horizons", "1,-2"]) == 2
    assert "--horizons" in capsys.readouterr().err


def test_calibrate_refuses_unknown_keys_and_bad_outputs(tmp_path, capsys):
    with pytest.raises(Exception, match="not fittable"):
        parse_params("link.latency_s,controller.kappa")
    assert main(["calibrate", str(tmp_path), "--params", "robot.x_m", "--out",
                 str(tmp_path / "f.toml")]) == 2
    assert "not fittable" in capsys.readouterr().err
    assert main(["calibrate", str(tmp_path), "--params", "link.latency_s", "--out",
                 str(tmp_path / "f.txt")]) == 2
    assert "must name a .toml file" in capsys.readouterr().err
    existing = tmp_path / "fit.toml"
    existing.write_text("# mine\n")
    assert main(["calibrate", str(tmp_path), "--params", "link.latency_s", "--out",
                 str(existing)]) == 2
    assert existing.read_text() == "# mine\n"
