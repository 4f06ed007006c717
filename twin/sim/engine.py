"""Which closed loop runs a scenario: the compiled one where it applies and is current, else
the Python one, and why (``summary.json``'s ``timing`` records the choice).

The compiled loop is *current* when the fingerprint it was built with equals the fingerprint of
the Python sources it mirrors, the closure of every name they use (``compiled.fingerprint``).
``engine = "auto"`` falls back to the Python loop when it is not, naming what changed;
``engine = "compiled"`` refuses. Once the controller and plant are built, ``confirmed`` checks
them (``glue.covered``): the C code is configured from those very objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from twin.errors import ScenarioError
from twin.scenario import Scenario
from twin.sim.compiled import fingerprint
from twin.sim.compiled import glue as compiled_loop

FLEET = "several robots run on the Python loop (the compiled loop covers one robot)"
NOT_BUILT = "the extension twin.sim.compiled._loop was not built"
NOT_COVERED = ('the compiled loop covers only controller.law = "blf" with bearing_source = '
               '"range_only", on ranging.source = "mocap" with an Euler estimator, no '
               '[ablation], ideal = false, a still target (target.motion = "still") and one '
               'robot (no [[robots]])')


@dataclass(frozen=True)
class EngineChoice:
    """The loop that runs (``"compiled"`` or ``"python"``), why, and the fingerprints."""

    engine: str
    reason: str
    changed: tuple[str, ...] = ()
    source_fingerprint: str = ""
    built_fingerprint: str = ""
    stale: bool = False

    def confirmed(self, not_mirrored: str | None) -> EngineChoice:
        """This choice once the controller and plant are built: ``not_mirrored`` is
        ``glue.covered``'s answer for them (None: the C code mirrors them). The compiled loop
        chosen for objects it does not mirror becomes the Python loop under "auto" (saying why)
        and an error when it was requested."""
        if self.engine != "compiled" or not_mirrored is None:
            return self
        why = f"the built objects are not what the compiled loop mirrors: {not_mirrored}"
        if self.reason == "requested":
            raise ScenarioError("engine", "compiled", why)
        return EngineChoice("python", f"auto: {why}", self.changed, self.source_fingerprint,
                            self.built_fingerprint, self.stale)

    def to_timing(self) -> dict[str, Any]:
        """The fields ``summary.json["timing"]`` records about the choice."""
        return {"engine": self.engine, "engine_reason": self.reason,
                "fingerprint": {"sources": self.source_fingerprint,
                                "built": self.built_fingerprint or None},
                "changed_since_build": list(self.changed)}


def _stale_reason(changed: list[str]) -> str:
    shown = ", ".join(changed[:6]) + (f" and {len(changed) - 6} more" if len(changed) > 6 else "")
    return (f"the compiled loop is stale: changed since it was built: {shown}; "
            "rebuild it with `pip install -e .`")


def engine_choice(scenario: Scenario, engine: str) -> EngineChoice:
    """Choose the loop for ``run_scenario(engine=...)``; a clear error before any work.

    Raises:
        ScenarioError: an unknown engine, or ``"compiled"`` where it is not built, does not
            cover the scenario, or is stale.
    """
    if engine not in compiled_loop.ENGINES:
        raise ScenarioError("engine", engine, f"must be one of {', '.join(compiled_loop.ENGINES)}")
    sources = fingerprint.combined(compiled_loop.source_fingerprint())
    built_items = compiled_loop.built_fingerprint()
    built = fingerprint.combined(built_items) if built_items else ""
    if scenario.fleet is not None:
        return _refuse_or_python(engine, FLEET, sources, built) if engine != "python" else \
            EngineChoice("python", f"requested (--engine python); {FLEET}", (), sources, built)
    if engine == "python":
        return EngineChoice("python", "requested (--engine python)", (), sources, built)
    if not compiled_loop.available():
        return _refuse_or_python(engine, NOT_BUILT, sources, built)
    if not compiled_loop.supports(scenario):
        c = scenario.controller
        why = (f"{NOT_COVERED}; this run has law {c.law!r}, bearing_source "
               f"{c.bearing_source!r}, ranging {scenario.ranging.source!r}, estimator "
               f"{scenario.estimator.kind!r}, ablation.mode {scenario.ablation.mode!r}, ideal "
               f"{str(scenario.ideal).lower()}, target.motion {scenario.target.motion!r}")
        return _refuse_or_python(engine, why, sources, built)
    changed = tuple(compiled_loop.drift())
    if changed:
        why = _stale_reason(list(changed))
        if engine == "compiled":
            raise ScenarioError("engine", engine, why)
        return EngineChoice("python", f"auto: {why}", changed, sources, built, stale=True)
    reason = "requested" if engine == "compiled" else "auto: covered and current"
    return EngineChoice("compiled", reason, (), sources, built)


def _refuse_or_python(engine: str, why: str, sources: str, built: str) -> EngineChoice:
    if engine == "compiled":
        raise ScenarioError("engine", engine, why)
    return EngineChoice("python", f"auto: {why}", (), sources, built)
