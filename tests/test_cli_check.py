"""``twin check``: the certificate of a scenario, its exit status, and every kind of bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from twin.cli import EXIT_FAILED, EXIT_INVALID, EXIT_OK, main

from .conftest import PAPER_MULTI, PAPER_SINGLE

TWIN = Path(sys.executable).with_name("twin")
JSON_KEYS = {"k", "Delta", "eta0", "W0", "kappa_threshold", "omega_bound_radps",
             "max_wheel_speed_bound_mps", "eigenvalues", "certified", "reasons"}


def twin(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(TWIN), "check", *args], capture_output=True, text=True,
                          timeout=60, check=False)


def check_json(capsys, *args: str) -> tuple[int, dict]:
    code = main(["check", "--json", *args])
    return code, json.loads(capsys.readouterr().out)


# ----------------------------------------------------------------------------- the paper


@pytest.mark.parametrize(("path", "kappa"), [(PAPER_SINGLE, 0.05), (PAPER_MULTI, 0.015)])
def test_paper_scenarios_print_the_papers_numbers_as_json(path, kappa):
    result = twin(str(path), "--json")
    assert result.returncode == EXIT_OK, result.stderr
    cert = json.loads(result.stdout)
    assert cert.keys() >= JSON_KEYS
    assert cert["certified"] is True and cert["reasons"] == []
    assert round(cert["k"], 4) == 1.4003
    assert round(cert["Delta"], 4) == 0.5649
    assert round(cert["eta0"], 4) == 0.4454
    assert round(cert["W0"], 4) == 0.7891
    assert round(cert["kappa_threshold"], 4) == 0.0433
    assert cert["kappa"] == kappa
    assert cert["max_wheel_speed_bound_mps"] < 0.8137
    assert all(len(pair) == 2 and pair[0] < 0 for pair in cert["eigenvalues"])


def test_human_readable_report_names_each_part_and_the_verdict():
    result = twin(str(PAPER_SINGLE))
    assert result.returncode == EXIT_OK and result.stderr == ""
    out = result.stdout
    for text in ("Assumption 1", "(ii) r_d < r_s + r_a: yes", "k = 1.4003", "Delta = 0.5649",
                 "eta(0) = 0.4454", "W(0) = 0.7891", "kappa threshold", "= 0.0433",
                 "|Omega| <=", "limit 0.8137 m/s", "eigenvalues", "CERTIFIED"):
        assert text in out, text
    assert "NOT CERTIFIED" not in out


def test_default_scenario_is_the_papers_multi_entry_case(capsys):
    code = main(["check"])
    out = capsys.readouterr().out
    assert code == EXIT_OK and out.startswith("paper_multi_entry") and "possibly several" in out


# ----------------------------------------------------------------------------- valid, not certified


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        (["controller.delta=0.6"], "delta = 0.6 > Delta = 0.564893"),
        (["robot.bearing_deg=200"], "initial bearing 200 deg"),
        (["robot.bearing_deg=15"], "eta(0) = "),
        (["robot.range_m=0.6", "robot.angle_deg=0"], "r0 = 0.6 m < r_a = 0.7 m"),
        (["controller.kappa=0.2"], "wheel speed bound"),
        (["controller.law=cao"], "no safety guarantee"),
        (["controller.direction=ccw"], "(clockwise frame) is not in (0, 180) deg"),
    ],
)
def test_valid_but_not_certified_exits_1_with_the_failing_condition(capsys, overrides, reason):
    args = [a for o in overrides for a in ("--set", o)]
    code, cert = check_json(capsys, *args)
    assert code == EXIT_FAILED
    assert cert["certified"] is False
    assert any(reason in r for r in cert["reasons"]), cert["reasons"]


def test_not_certified_text_lists_the_reasons():
    result = twin("--set", "controller.delta=0.6", "--set", "controller.kappa=0.2")
    assert result.returncode == EXIT_FAILED
    assert "NOT CERTIFIED" in result.stdout
    assert "  - delta = 0.6 > Delta" in result.stdout


def test_ccw_with_a_mirrored_start_is_certified(capsys):
    code, cert = check_json(capsys, "--set", "controller.direction=ccw",
                            "--set", "robot.bearing_deg=-38")
    assert code == EXIT_OK and cert["direction"] == "ccw"
    assert round(cert["eta0"], 4) == 0.4454


def test_json_is_strict_even_when_quantities_are_undefined(capsys):
    code, cert = check_json(capsys, "--set", "robot.bearing_deg=200")
    assert code == EXIT_FAILED and cert["W0"] is None and cert["kappa_threshold"] is None


# ----------------------------------------------------------------------------- invalid input


def _one_line_error(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == EXIT_INVALID, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_unreadable_file_exits_2_naming_the_file(tmp_path):
    missing = tmp_path / "missing.toml"
    line = _one_line_error(twin(str(missing)))
    assert str(missing) in line and "cannot read" in line


def test_file_that_is_not_toml_exits_2(write_scenario):
    path = write_scenario("name = [unclosed\n")
    line = _one_line_error(twin(str(path)))
    assert str(path) in line and "TOML" in line


def test_unknown_key_exits_2_naming_the_key():
    line = _one_line_error(twin("--set", "controller.kapa=0.05"))
    assert "controller.kapa" in line and "unknown key" in line


def test_wrong_type_exits_2_naming_key_value_and_rule():
    line = _one_line_error(twin("--set", 'controller.kappa="fast"'))
    assert "controller.kappa" in line and "'fast'" in line and "must be a number" in line


def test_malformed_override_exits_2():
    line = _one_line_error(twin("--set", "controller.kappa"))
    assert "controller.kappa" in line and "section.key=value" in line


@pytest.mark.parametrize(
    ("radii", "condition"),
    [
        ({"desired_m": 0.69}, "(i) r_d > r_a > r_s"),
        ({"auxiliary_m": 0.5}, "(ii) r_d < r_s + r_a"),
        ({"auxiliary_m": 0.62, "safety_m": 0.39}, "(iii) r_a^2 > r_d r_s"),
    ],
)
def test_radii_breaking_assumption_1_exit_2_naming_the_condition(capsys, radii, condition):
    args = [a for key, value in radii.items() for a in ("--set", f"circles.{key}={value}")]
    code = main(["check", *args])
    captured = capsys.readouterr()
    assert code == EXIT_INVALID and captured.out == ""
    line = captured.err.strip()
    assert "\n" not in line and line.startswith("twin: error: circles")
    assert condition in line
    for value in radii.values():
        assert f"{value:g}" in line


def test_negative_delta_exits_2_naming_the_key(capsys):
    code = main(["check", "--set", "controller.delta=-0.5"])
    err = capsys.readouterr().err
    assert code == EXIT_INVALID and "controller.delta" in err and "-0.5" in err and "> 0" in err


@pytest.mark.parametrize("law", ["blf", "blf_robust"])
def test_no_certificate_holds_for_a_moving_target(law, capsys):
    """The paper's analysis (and blf_robust's) assume a still target: a moving one is never
    certified, and the reason says why (exit 1)."""
    code = main(["check", str(PAPER_MULTI), "--set", f"controller.law={law}", "--set",
                 "target.motion=constant_velocity", "--set", "target.velocity_mps=[0.1, 0.0]"])
    out = capsys.readouterr().out
    assert code == EXIT_FAILED and "NOT CERTIFIED" in out
    assert "assume a still target" in out
    assert main(["check", str(PAPER_MULTI), "--set", f"controller.law={law}"]) in (
        EXIT_OK, EXIT_FAILED)
