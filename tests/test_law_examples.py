"""examples/laws: both laws run as `twin run` smoke tests, and their params and certify work."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from twin.errors import ScenarioError
from twin.paths import REPO_ROOT
from twin.recording.csv_sink import read_trace_csv
from twin.scenario import load_scenario

from .law_fixtures import TWIN, env_with

EXAMPLES = REPO_ROOT / "examples" / "laws"
LAWS = {"range_only": ("rdot_hat", "range_error"),
        "cbf_filter": ("h", "bound_radps", "nominal_radps", "active")}


@pytest.fixture
def on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


@pytest.mark.parametrize("name", sorted(LAWS))
def test_example_runs_under_twin_run(tmp_path, name):
    out = tmp_path / name
    done = subprocess.run([*TWIN, "run", str(EXAMPLES / f"{name}.toml"), "--set",
                           "duration_s=8", "--no-record", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, env=env_with(EXAMPLES))
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["safe"]
    assert summary["law"]["diagnostics"] == list(LAWS[name])
    cols = read_trace_csv(out / "trace.csv")
    for diagnostic in LAWS[name]:
        assert np.isfinite(cols[f"law_{diagnostic}"]).sum() > 300


def test_range_only_law_ignores_the_range_rate_estimate(on_path):
    from range_only_washout import RangeOnlyWashout

    scenario = load_scenario(EXAMPLES / "range_only.toml")
    from twin.law.binding import law_context
    from twin.law.record import Measurement

    law = RangeOnlyWashout(dict(scenario.controller.params), law_context(scenario))
    outs = []
    for rdot in (-0.5, 0.0, 0.5):
        law.reset()
        m = Measurement(0.0, 0.02, 1.2, rdot, float("nan"), 0.6, scenario.circles, "cw", {})
        outs.append(law(m))
    assert outs[0] == outs[1] == outs[2]


@pytest.mark.parametrize(("name", "override"), [("range_only", "controller.params.tau_s=-1.0"),
                                                ("range_only", "controller.params.a=-5.0"),
                                                ("cbf_filter", "controller.params.typo=1.0")])
def test_example_params_are_checked(on_path, name, override):
    with pytest.raises(ScenarioError) as info:
        load_scenario(EXAMPLES / f"{name}.toml", [override])
    assert info.value.key == "controller.params"


def test_check_reports_the_module_certificate_or_none():
    cbf = subprocess.run([*TWIN, "check", str(EXAMPLES / "cbf_filter.toml")], capture_output=True,
                         text=True, timeout=60, env=env_with(EXAMPLES))
    assert cbf.returncode == 1, cbf.stderr
    assert "certify()" in cbf.stdout and "wheel_bound_mps" in cbf.stdout
    assert "NOT CERTIFIED" in cbf.stdout
    ro = subprocess.run([*TWIN, "check", str(EXAMPLES / "range_only.toml"), "--json"],
                        capture_output=True, text=True, timeout=60, env=env_with(EXAMPLES))
    assert ro.returncode == 1
    assert json.loads(ro.stdout)["certificate"] is None
