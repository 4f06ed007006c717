"""A 100,000-run sweep's checks are arithmetic (issue 27, item 6): a bounded number of scenarios
is validated, and a bad value at a range's end or corner is still refused before any run."""

from __future__ import annotations

from pathlib import Path

import pytest

from twin.errors import SweepError
from twin.paths import DEFAULT_SCENARIO
from twin.sweeps.expand import EXACT_CHECK_RUNS, check_note, probe_runs
from twin.sweeps.spec import MAX_RUNS, check_runs, expand, load_sweep


def sweep(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(f'base = "{DEFAULT_SCENARIO}"\nseed = 1\n' + body, encoding="utf-8")
    return path


def test_a_100000_run_sweep_validates_a_few_scenarios(tmp_path):
    spec = load_sweep(sweep(tmp_path, f'runs = {MAX_RUNS // 2}\n[grid]\n'
                            '"controller.kappa" = [0.015, 0.05]\n[random]\n'
                            '"robot.range_m" = [0.45, 2.2]\n"robot.bearing_deg" = [2.0, 178.0]\n'))
    runs = expand(spec)
    assert len(runs) == MAX_RUNS
    probes = probe_runs(spec, runs)
    assert len(probes) == 2 * (1 + 4)  # G x (sample 0 + 2^2 corners)
    assert check_runs(spec, runs) is not None
    assert "checked every grid point at the ends and corners" in check_note(spec, runs)


def test_small_sweeps_check_every_run(tmp_path):
    spec = load_sweep(sweep(tmp_path, f'runs = {EXACT_CHECK_RUNS}\n[random]\n'
                            '"robot.range_m" = [0.45, 2.2]\n'))
    runs = expand(spec)
    assert len(probe_runs(spec, runs)) == len(runs) and check_note(spec, runs) is None


@pytest.mark.parametrize(("random", "key"), [
    ('"robot.range_m" = [0.45, 1500.0]', "random.robot.range_m"),  # the high end
    ('"controller.kappa" = [1e-12, 0.05]', "random.controller.kappa"),  # the low end
    # Assumption 1 fails only at the corner (auxiliary low, safety high)
    ('"circles.auxiliary_m" = [0.6, 0.8]\n"circles.safety_m" = [0.3, 0.7]', "circles"),
])
def test_a_bad_end_or_corner_of_a_range_is_refused_before_any_run(tmp_path, random, key):
    spec = load_sweep(sweep(tmp_path, f"runs = 20000\n[random]\n{random}\n"))
    with pytest.raises(SweepError) as info:
        check_runs(spec, expand(spec))
    assert info.value.key == key


def test_a_sweep_prints_no_matplotlib_warning(tmp_path, capsys):
    """Issue 27 item 18: the legend warning of most sweeps (no labelled artist) is gone."""
    import warnings

    from twin.cli import main

    path = sweep(tmp_path, '[set]\nduration_s = 0.5\n[grid]\n"robot.range_m" = [0.9, 1.2]\n')
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "1",
                     "--quiet"]) in (0, 1)
    assert not [w for w in caught if "No artists with labels" in str(w.message)]
    assert "UserWarning" not in capsys.readouterr().err
