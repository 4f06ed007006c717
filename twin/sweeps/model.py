"""The sweep's values: ``SweepSpec`` (a parsed sweep file), ``RunSpec`` (one run), and
``toml_value`` (a value as the one line of TOML that ``--set`` parses back)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from twin.scenario.overrides import UNSET

SWEEP_KEYS = ("base", "runs", "seed", "name", "description", "set", "grid", "random")
SECTIONS = ("set", "grid", "random")
DERIVED_KEYS = ("seed",)
"""Scenario keys a sweep may not override: each run's seed is derived from the sweep seed."""


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file.

    Attributes:
        path: the sweep file.
        base: the base scenario file, resolved against the sweep file's folder.
        samples: random samples per grid point (1 without a ``[random]`` table).
        seed: the sweep seed [-].
        fixed: ``[set]`` overrides as (dotted key, value), in file order.
        grid: ``[grid]`` as (dotted key, values), in file order.
        random: ``[random]`` as (dotted key, low, high), in file order.
        notes: warnings for the user (e.g. ``runs`` ignored without ``[random]``).
    """

    path: Path
    base: Path
    samples: int
    seed: int
    name: str
    description: str
    fixed: tuple[tuple[str, Any], ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    random: tuple[tuple[str, float, float], ...]
    notes: tuple[str, ...] = ()

    @property
    def swept_keys(self) -> tuple[str, ...]:
        """Grid keys, then random keys, in file order: the table's swept columns."""
        return tuple(k for k, _ in self.grid) + tuple(k for k, _, _ in self.random)

    @property
    def grid_points(self) -> int:
        """Number of grid points G (1 without a ``[grid]``)."""
        return math.prod(len(values) for _, values in self.grid)

    @property
    def total_runs(self) -> int:
        """samples x G."""
        return self.samples * self.grid_points


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything a worker needs, nothing it has to look up.

    Attributes:
        index: run index in [0, total_runs).
        seed: the run's derived seed (passed as the ``seed`` override) [-].
        base: the base scenario file (absolute path, as a string so it pickles anywhere).
        swept: (dotted key, value) of every swept key, in ``SweepSpec.swept_keys`` order.
        overrides: ``[set]``, then the swept values, then ``seed``: what ``load_scenario`` gets.
    """

    index: int
    seed: int
    base: str
    swept: tuple[tuple[str, Any], ...]
    overrides: tuple[tuple[str, Any], ...]

    def override_map(self) -> dict[str, Any]:
        return dict(self.overrides)


def toml_value(value: Any) -> str:
    """A value as one line of TOML, as ``--set key=<text>`` parses it back (``1.5``, ``"cw"``);
    a removed key (``UNSET``, from ``twin.sweep(..., set={key: None})``) as ``<unset>``."""
    if value is UNSET:
        return repr(UNSET)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = ", ".join(f"{tomli_w.dumps({k: 0}).partition('=')[0].strip()} = {toml_value(v)}"
                          for k, v in value.items())
        return "{" + items + "}"
    return tomli_w.dumps({"v": value}).partition("=")[2].strip()
