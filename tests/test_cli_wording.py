"""What the CLI prints: words a person reads the same way the numbers mean."""

from __future__ import annotations

import math

import pytest

from tests.conftest import PAPER_MULTI
from twin.cli import EXIT_INVALID, main
from twin.cli.check import _wheel_bound
from twin.cli.run import format_summary

SWEEP = PAPER_MULTI.parent / "sweeps" / "kappa_threshold.toml"


def _summary(**fields):
    base = {"scenario": "s", "seed": 1, "status": "ok", "min_range_m": 0.35,
            "min_hull_range_m": 0.28, "safe": False, "aux_entries": 2, "converged_at_s": None,
            "expectations": []}
    return {**base, **fields}


def test_a_breach_is_not_printed_beside_ok(tmp_path):
    text = format_summary(_summary(), tmp_path, False)
    first, second = text.splitlines()[:2]
    assert "ok" not in first and "ran to the end" in first
    assert "NOT SAFE: breached r_s" in second and "safe: False" not in second
    assert "0.2800 m of the body's rim" in second and "hull" not in text


def test_a_safe_run_says_it_kept_r_s(tmp_path):
    text = format_summary(_summary(safe=True, converged_at_s=42.06), tmp_path, False)
    assert "safe: kept r >= r_s" in text and "converged at 42.1 s" in text


def test_no_convergence_is_said_in_words(tmp_path):
    text = format_summary(_summary(), tmp_path, False)
    assert "did not converge onto C_d within the run" in text
    assert "converged at n/a" not in text


def test_an_undefined_wheel_bound_says_why():
    class Cert:
        max_wheel_speed_bound_mps = math.inf
    assert "no bound" in _wheel_bound(Cert()) and "undefined" not in _wheel_bound(Cert())
    Cert.max_wheel_speed_bound_mps = 0.61
    assert _wheel_bound(Cert()) == "wheels <= 0.6100 m/s"


@pytest.mark.parametrize("command", ["run", "check"])
def test_a_sweep_file_given_as_a_scenario_names_twin_sweep(command, capsys, tmp_path):
    args = [command, str(SWEEP)] + (["--out", str(tmp_path / "r")] if command == "run" else [])
    assert main(args) == EXIT_INVALID
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "is a sweep file" in err and f"twin sweep {SWEEP}" in err
    assert "unknown key" not in err
    assert not (tmp_path / "r").exists()


def test_a_scenario_given_to_twin_sweep_names_twin_run(capsys, tmp_path):
    assert main(["sweep", str(PAPER_MULTI), "--out", str(tmp_path / "s")]) == EXIT_INVALID
    err = capsys.readouterr().err.strip()
    assert "is a scenario, not a sweep file" in err and f"twin run {PAPER_MULTI}" in err
    assert "unknown key" not in err and not (tmp_path / "s").exists()
