"""Every value that reaches arithmetic is checked where it is read, with key, value and rule, and
``twin check`` runs those checks (issue 27, items 14 and 16)."""

from __future__ import annotations

from pathlib import Path

import pytest

from twin.cli import main
from twin.paths import REPO_ROOT
from twin.scenario import load_scenario
from twin.scenario.bounds import MAGNITUDES
from twin.sweeps.spec import check_runs, expand, load_sweep

from .conftest import PAPER_MULTI


@pytest.mark.parametrize(("items", "key", "rule"), [
    (["controller.rate_hz=1e-10"], "controller.rate_hz", "must be >= 0.01 Hz"),
    (["controller.rate_hz=1e-13"], "controller.rate_hz", "must be >= 0.01 Hz"),
    (["controller.rate_hz=1e-12"], "controller.rate_hz", "must be >= 0.01 Hz"),
    (['ranging.source="radio"', "ranging.stale_after_s=1e300"], "ranging.stale_after_s",
     "must be in [0, 86400] s"),
    (['ranging.source="radio"', "ranging.noise_std_m=1e300"], "ranging.noise_std_m",
     "must be in [0, 100] m"),
    (['ranging.source="radio"', "ranging.bias_m=1e300"], "ranging.bias_m", "[-100, 100] m"),
    (['ranging.source="radio"', "ranging.rate_hz=1e-300"], "ranging.rate_hz", ">= 0.01 Hz"),
    (['estimator.kind="kalman"', "estimator.noise_std_m=1e300"], "estimator.noise_std_m",
     "[1e-06, 100] m"),
    (['estimator.kind="alpha_beta"', "estimator.accel_std_mps2=1e300"],
     "estimator.accel_std_mps2", "[1e-06, 1000] m/s^2"),
    (['estimator.kind="line_fit"', "estimator.noise_std_m=1e300"], "estimator.noise_std_m",
     "[1e-06, 100] m"),
    (['estimator.kind="line_fit"', "estimator.window_s=0.001"], "estimator.window_s",
     "a line fit needs at least 3 readings"),
    (['estimator.kind="line_fit"', "estimator.window_s=1e300"], "estimator.window_s",
     "[0, 60] s"),
    (["mocap.position_noise_m=1e300"], "mocap.position_noise_m", "[0, 100] m"),
    (["target.x_m=1e300"], "target.x_m", "[-1000, 1000] m"),
    (["controller.kappa=1e300"], "controller.kappa", "[1e-09, 1000]"),
    (["controller.delta=1e-300"], "controller.delta", "[1e-06, 100]"),
])
def test_check_and_run_refuse_a_value_that_cannot_run(tmp_path, capsys, items, key, rule):
    sets = [word for item in items for word in ("--set", item)]
    assert main(["check", str(PAPER_MULTI), *sets]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"twin: error: {key} = ") and rule in err[0]
    out = tmp_path / "out"
    assert main(["run", str(PAPER_MULTI), *sets, "--out", str(out)]) == 2
    assert not out.exists()  # refused before the folder


@pytest.mark.parametrize("items", [
    ["controller.rate_hz=0.01"],
    ['ranging.source="radio"', "ranging.stale_after_s=86400", "ranging.noise_std_m=100"],
    ['estimator.kind="line_fit"', "estimator.window_s=60", "estimator.noise_std_m=1e-6"],
    ['estimator.kind="alpha_beta"', "estimator.accel_std_mps2=1000"],
    ["controller.kappa=1000", "controller.delta=1e-6"],
])
def test_the_edges_of_each_range_run(items):
    from twin.sim.loop import run_scenario

    summary = run_scenario(load_scenario(PAPER_MULTI, ["duration_s=2", *items])).summary
    assert summary["status"] == "ok", summary.get("error")


def test_every_range_names_a_schema_key():
    from twin.scenario.schema import SCHEMA

    for dotted in MAGNITUDES:
        section, _, key = dotted.partition(".")
        assert key in SCHEMA[section], dotted


SHIPPED = sorted((REPO_ROOT / "scenarios").glob("*.toml"))
SWEEPS = sorted((REPO_ROOT / "scenarios" / "sweeps").glob("*.toml"))


@pytest.mark.parametrize("path", SHIPPED + sorted((REPO_ROOT / "examples" / "laws").glob(
    "[!s]*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_pass_the_checks(path: Path, monkeypatch):
    monkeypatch.syspath_prepend(str(REPO_ROOT / "examples" / "laws"))
    load_scenario(path)


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.name)
def test_shipped_sweeps_pass_the_checks(path: Path):
    spec = load_sweep(path)
    assert check_runs(spec, expand(spec)) is not None
