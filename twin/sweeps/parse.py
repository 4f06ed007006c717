"""Parsing a sweep file: its structure, its keys and its bounds (not yet against the scenario).

Bounds, checked by arithmetic before anything is expanded: at most ``MAX_RUNS`` runs in all
(samples x grid points) and ``MAX_GRID_VALUES`` values per grid key. Every failure is
``SweepError(key, value, rule)`` (exit 2).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from twin.errors import ScenarioError, SweepError
from twin.scenario import read_toml
from twin.scenario.fields import folder_name
from twin.sweeps.model import DERIVED_KEYS, SECTIONS, SWEEP_KEYS, SweepSpec, toml_value

MAX_RUNS = 100_000
"""Most runs in one sweep. The checks before the first run cost about 0.15 ms and 4 kB per run
(measured: 1.5 s and 40 MB for 10 000 runs), so at most some 15 s and 0.4 GB; the runs
themselves, at about 1 s each for the paper's 150 s, some 14 h on two cores."""
MAX_GRID_VALUES = 10_000
"""Most values of one grid key."""


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and parse a sweep file; ``ScenarioFileError`` or ``SweepError`` on bad input."""
    return parse_sweep(read_toml(path), path)


def parse_sweep(data: Mapping[str, Any], path: str | Path) -> SweepSpec:
    """Check the structure of a sweep file's table (not yet against the scenario)."""
    path = Path(path)
    for key in data:
        if key not in SWEEP_KEYS:
            known = ", ".join(SWEEP_KEYS)
            raise SweepError(key, data[key], f"unknown key or section; a sweep has: {known}")
    base = _base(data.get("base"), path)
    seed = _integer("seed", data.get("seed", 0), minimum=0, maximum=2**63 - 1)
    tables = {s: _flatten(s, data.get(s, {})) for s in SECTIONS}
    _no_overlap(tables)
    fixed = tuple(tables["set"].items())
    grid = tuple((k, _grid_values(k, v)) for k, v in tables["grid"].items())
    random = tuple((k, *_bounds(k, v)) for k, v in tables["random"].items())
    samples, notes = _samples(data, has_random="random" in data)
    _check_size(samples, grid)
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        raise SweepError("name", name, "must be a string usable as a folder name")
    try:
        folder_name("name", name)
    except ScenarioError as error:
        raise SweepError("name", name, error.rule) from None
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError("description", description, "must be a string")
    return SweepSpec(path, base, samples, seed, name, description, fixed, grid, random, notes)


def _base(value: Any, path: Path) -> Path:
    if value is None:
        raise SweepError("base", None, "is required: the scenario file the sweep varies")
    if not isinstance(value, str) or not value.strip():
        raise SweepError("base", value, "must be a path to a scenario file")
    base = Path(value)
    if not base.is_absolute():
        base = path.parent / base
    base = base.resolve()
    if base.is_dir():
        raise SweepError("base", value, f"is a folder ({base}), not a scenario file")
    if not base.is_file():
        where = f"{base}; relative paths start at the sweep file's folder"
        raise SweepError("base", value, f"no such file ({where})")
    return base


def _check_size(samples: int, grid: tuple[tuple[str, tuple[Any, ...]], ...]) -> None:
    """At most ``MAX_RUNS`` runs in all: samples x the product of the grid sizes (arithmetic)."""
    points = math.prod(len(values) for _, values in grid)
    total = samples * points
    if total > MAX_RUNS:
        sizes = " x ".join([str(samples), *(str(len(v)) for _, v in grid)])
        key = "runs" if samples > 1 or not grid else f"grid.{grid[-1][0]}"
        shown = samples if key == "runs" else len(grid[-1][1])
        raise SweepError(key, shown, f"the sweep would have {sizes} = {total:.3g} runs; the "
                         f"limit is {MAX_RUNS} (split it into several sweeps)")


def _integer(key: str, value: Any, *, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SweepError(key, value, "must be an integer")
    if value < minimum:
        raise SweepError(key, value, f"must be >= {minimum}")
    if maximum is not None and value > maximum:
        raise SweepError(key, value, f"must be <= {maximum}")
    return value


def _samples(data: Mapping[str, Any], *, has_random: bool) -> tuple[int, tuple[str, ...]]:
    if has_random:
        if "runs" not in data:
            rule = "is required with a [random] section: samples per grid point"
            raise SweepError("runs", None, rule)
        return _integer("runs", data["runs"], minimum=1, maximum=MAX_RUNS), ()
    if "runs" in data:
        runs = _integer("runs", data["runs"], minimum=1, maximum=MAX_RUNS)
        if runs != 1:
            note = (
                f"runs = {runs} ignored: without a [random] section the sweep is the grid alone "
                "(add an empty [random] table to repeat every grid point with fresh seeds)"
            )
            return 1, (note,)
    return 1, ()


def _flatten(section: str, table: Any) -> dict[str, Any]:
    """``{"a": {"b": 1}, "c.d": 2}`` -> ``{"a.b": 1, "c.d": 2}`` (quoted or bare dotted keys)."""
    if not isinstance(table, Mapping):
        raise SweepError(section, table, "must be a table of dotted scenario keys")
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, Mapping):
            for sub, leaf in _flatten(f"{section}.{key}", value).items():
                out[f"{key}.{sub}"] = leaf
        else:
            out[key] = value
    for key in out:
        if key in DERIVED_KEYS:
            rule = "each run's seed is derived: set seed at the top of the sweep file"
            raise SweepError(f"{section}.{key}", out[key], rule)
    return out


def _no_overlap(tables: Mapping[str, Mapping[str, Any]]) -> None:
    for first, second in itertools.combinations(SECTIONS, 2):
        for key in tables[first].keys() & tables[second].keys():
            value = tables[second][key]
            raise SweepError(f"{second}.{key}", value, f"is already given in [{first}]")


def _grid_values(key: str, values: Any) -> tuple[Any, ...]:
    dotted = f"grid.{key}"
    if not isinstance(values, list):
        raise SweepError(dotted, values, "must be a list of values")
    if not values:
        raise SweepError(dotted, values, "must list at least one value")
    if len(values) > MAX_GRID_VALUES:
        raise SweepError(dotted, f"{len(values)} values", f"must list at most {MAX_GRID_VALUES}")
    shown = [toml_value(v) for v in values]
    if len(set(shown)) != len(shown):
        raise SweepError(dotted, values, "values must be distinct")
    return tuple(values)


def _bounds(key: str, value: Any) -> tuple[float, float]:
    dotted = f"random.{key}"
    if not isinstance(value, list) or len(value) != 2:
        raise SweepError(dotted, value, "must be [low, high]")
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        raise SweepError(dotted, value, "low and high must be numbers")
    low, high = float(value[0]), float(value[1])
    if not (math.isfinite(low) and math.isfinite(high)):
        raise SweepError(dotted, value, "low and high must be finite")
    if low > high:
        raise SweepError(dotted, value, "low must not exceed high")
    return low, high
