"""Which closed loop runs a scenario: the compiled one where it applies and is current, else
the Python one."""

from __future__ import annotations

from twin.errors import ScenarioError
from twin.scenario import Scenario
from twin.sim.compiled import glue as compiled_loop


def choose_engine(scenario: Scenario, engine: str) -> str:
    """"python" or "compiled" for ``run_scenario(engine=...)``; a clear error before any work."""
    if engine not in compiled_loop.ENGINES:
        raise ScenarioError("engine", engine, f"must be one of {', '.join(compiled_loop.ENGINES)}")
    fits = compiled_loop.available() and compiled_loop.supports(scenario)
    if engine == "compiled" and not fits:
        why = ("the extension twin.sim.compiled._loop was not built, or MuJoCo's "
               "mj_step cannot be found for it"
               if not compiled_loop.available()
               else 'it runs only controller.law = "blf" with bearing_source = "range_only"')
        raise ScenarioError("engine", engine, why)
    return "compiled" if engine == "compiled" or (engine == "auto" and fits) else "python"


def engine_reason(scenario: Scenario, requested: str, chosen: str) -> str:
    """Why ``chosen`` runs the scenario (``summary.json``'s ``timing.engine_reason``)."""
    c = scenario.controller
    if chosen == "compiled":
        return ('the compiled loop covers controller.law = "blf" with bearing_source = '
                f'"range_only" (engine = "{requested}")')
    if requested == "python":
        return 'engine = "python" was requested'
    if not compiled_loop.supports(scenario):
        return ('the compiled loop covers only controller.law = "blf" with bearing_source = '
                f'"range_only"; this run has law {c.law!r}, bearing_source {c.bearing_source!r}')
    return "the compiled extension twin.sim.compiled._loop is not available"
