"""Scenarios: the TOML schema, loading with ``--set`` overrides, validation, expectations, and
the design step from a scenario to the paper's parameters (``design``), and ``ideal = true``
(``ideal``: the keys it sets, and ``exact_unicycle``, the scenario's law on the exact unicycle).

The public names a caller needs are re-exported here: ``load_scenario``, ``Scenario`` and its
config dataclasses, ``parse_overrides``, ``scenario_to_dict``, ``read_toml``.
"""

from twin.scenario.ablation import AblationConfig
from twin.scenario.config import (
    ControllerConfig,
    EstimatorConfig,
    FleetConfig,
    FleetMember,
    LabConfig,
    LinkConfig,
    MocapConfig,
    PhysicsConfig,
    RangingConfig,
    RobotConfig,
    Scenario,
    SummaryConfig,
    TargetConfig,
)
from twin.scenario.ideal import IDEAL_KEYS, exact_unicycle
from twin.scenario.overrides import apply_overrides, parse_overrides
from twin.scenario.toml_io import read_toml, scenario_to_dict
from twin.scenario.validate import load_scenario, validate

__all__ = [
    "IDEAL_KEYS",
    "AblationConfig",
    "ControllerConfig",
    "EstimatorConfig",
    "FleetConfig",
    "FleetMember",
    "LabConfig",
    "LinkConfig",
    "MocapConfig",
    "PhysicsConfig",
    "RangingConfig",
    "RobotConfig",
    "Scenario",
    "SummaryConfig",
    "TargetConfig",
    "apply_overrides",
    "exact_unicycle",
    "load_scenario",
    "parse_overrides",
    "read_toml",
    "scenario_to_dict",
    "validate",
]
