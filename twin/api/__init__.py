"""The twin as a Python library: load, run, sweep and check scenarios without the shell.

    import twin
    s = twin.load_scenario("paper_multi_entry", set={"duration_s": 40})
    r = twin.run(s)                         # r.summary, r.trace (DataFrame), r.events
    r2 = twin.run(s.replace({"controller.kappa": 0.05}), out="logs/k05", record=True)
    t = twin.sweep("scenarios/sweeps/paper_theta.toml", workers=2).table
    twin.check(s).certified

The command line is built on the same steps; every function validates its input exactly as
the ``twin`` command does and raises the same errors (``ScenarioError(key, value, rule)``).
"""

from twin.api.certificates import CheckResult, check
from twin.api.run_results import Run, load_run, run
from twin.api.scenarios import load_scenario
from twin.api.summary import Summary
from twin.api.sweep_results import SweepResult, sweep

__all__ = [
    "CheckResult", "Run", "Summary", "SweepResult", "check", "load_run", "load_scenario", "run",
    "sweep",
]
