"""``load_scenario`` for Python callers: dotted-key changes as a dict, keys to remove as a list."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from twin.errors import ScenarioError
from twin.paths import SCENARIOS_DIR
from twin.scenario import Scenario
from twin.scenario import load_scenario as load_scenario_file
from twin.scenario.validate import scenario_overrides


def scenario_path(path: str | Path) -> Path:
    """``path`` as given, or a shipped scenario by name (``"paper_multi_entry"``)."""
    given = Path(path)
    if given.exists() or given.suffix:
        return given
    shipped = SCENARIOS_DIR / f"{given.name}.toml"
    return shipped if shipped.exists() else given


def load_scenario(path: str | Path, set: Mapping[str, Any] | None = None,
                  unset: Iterable[str] = ()) -> Scenario:
    """Read a scenario file, apply changes and validate it exactly as ``twin run`` does.

    Args:
        path: a TOML scenario file, or the name of a shipped one (``"paper_multi_entry"``).
        set: dotted keys to change, ``{"controller.kappa": 0.05, "duration_s": 40}`` (the
            values are Python values, not TOML text; ``controller.law`` may be a function or a
            class); the same as ``--set`` items.
        unset: dotted keys to remove, as ``--unset`` (applied before ``set``).

    Returns:
        The frozen ``Scenario``; ``scenario.replace(...)`` derives others from it.

    Raises:
        ScenarioError: naming the key, the value and the rule, as the command line does.
    """
    if isinstance(unset, str):
        raise ScenarioError("unset", unset, "must be a list of dotted keys, not one string")
    changes: dict[str, Any] = {key: None for key in unset}
    changes.update(set or {})
    return load_scenario_file(scenario_path(path), scenario_overrides(changes))
