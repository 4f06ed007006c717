"""Khepera IV digital twin for range-based safe circumnavigation of a hostile target.

A library first, with the ``twin`` command on top:

- ``twin.load_scenario(path, set={...}, unset=[...]) -> Scenario`` (``Scenario.replace``);
- ``twin.run(scenario, out=None, record=False, engine="auto") -> Run`` (``.summary``,
  ``.trace`` as a pandas DataFrame, ``.events``, ``.plot()``, ``.show()``);
  ``twin.load_run(folder) -> Run``;
- ``twin.sweep(spec_or_path, workers=..., scheduler=None, progress=True) -> SweepResult``
  (``.table``, ``.report()``, ``.show()``);
- ``twin.check(scenario) -> CheckResult`` (the design certificate).

Errors: ``twin.ScenarioError`` (bad input: key, value, rule) and the other types of
``twin.errors``. Importing ``twin`` is cheap: MuJoCo, rerun and pandas load when a run needs them.

Data flows one way, one subpackage per layer (``docs/architecture.md``; the layers are
import-linter contracts in ``pyproject.toml``); the paper's mathematics lives in
:mod:`twin.control` with no MuJoCo or I/O in it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_API = ("CheckResult", "Run", "Summary", "SweepResult", "check", "load_run", "load_scenario",
        "run", "sweep")
_ERRORS = ("ScenarioError", "TwinError")

__all__ = [
    "CheckResult", "Run", "ScenarioError", "Summary", "SweepResult", "TwinError", "__version__",
    "check", "load_run", "load_scenario", "run", "sweep",
]

if TYPE_CHECKING:
    from twin.api import (
        CheckResult,
        Run,
        Summary,
        SweepResult,
        check,
        load_run,
        load_scenario,
        run,
        sweep,
    )
    from twin.errors import ScenarioError, TwinError


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module("twin.api"), name)
    if name in _ERRORS:
        return getattr(importlib.import_module("twin.errors"), name)
    raise AttributeError(f"module 'twin' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
