"""A sweep file: its model, its validation, and its expansion into one ``RunSpec`` per run.

A sweep file (TOML) names a base scenario and the overrides to vary::

    base = "../paper_multi_entry.toml"   # relative to the sweep file, or absolute
    runs = 200                           # random samples; each is combined with every grid point
    seed = 7                             # the sweep seed: every random value and run seed follows
    [set]     # "dotted.key" = value: fixed overrides for every run (same keys as --set)
    [grid]    # "dotted.key" = [v1, v2, ...]: cartesian product, first key slowest
    [random]  # "dotted.key" = [low, high]: uniform on [low, high), drawn from the sweep seed

Total runs = runs x (product of grid sizes) with a ``[random]`` table, the grid alone without one.
Run ``i`` (sample ``s = i // G``, grid point ``g = i % G`` for ``G`` grid points) gets the seed
``SeedSequence(seed, spawn_key=(i,)).generate_state(1)[0]`` (the i-th child of
``SeedSequence(seed).spawn(n)``), a pure function of (sweep seed, run index). The random values are
drawn once, row by row (sample, then key in file order), from ``numpy.random.default_rng(seed)``, so
the run list is the same whatever executes it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from twin.errors import ScenarioError
from twin.scenario import Scenario, read_toml

SWEEP_KEYS = ("base", "runs", "seed", "name", "description", "set", "grid", "random")
SECTIONS = ("set", "grid", "random")
DERIVED_KEYS = ("seed",)
"""Scenario keys a sweep may not override: each run's seed is derived from the sweep seed."""


class SweepError(ScenarioError):
    """A sweep file, or the folder a sweep writes to, is invalid (exit status 2).

    ``key`` names the sweep-file key (``grid.controller.kappa``, ``runs``, ``--out``), ``value`` the
    offending value and ``rule`` what it must satisfy.
    """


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


# ----------------------------------------------------------------------------- parsing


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
    seed = _integer("seed", data.get("seed", 0), minimum=0)
    tables = {s: _flatten(s, data.get(s, {})) for s in SECTIONS}
    _no_overlap(tables)
    fixed = tuple(tables["set"].items())
    grid = tuple((k, _grid_values(k, v)) for k, v in tables["grid"].items())
    random = tuple((k, *_bounds(k, v)) for k, v in tables["random"].items())
    samples, notes = _samples(data, has_random="random" in data)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise SweepError("name", name, "must be a non-empty string")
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
    if not base.is_file():
        where = f"{base}; relative paths start at the sweep file's folder"
        raise SweepError("base", value, f"no such file ({where})")
    return base


def _integer(key: str, value: Any, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SweepError(key, value, "must be an integer")
    if value < minimum:
        raise SweepError(key, value, f"must be >= {minimum}")
    return value


def _samples(data: Mapping[str, Any], *, has_random: bool) -> tuple[int, tuple[str, ...]]:
    if has_random:
        if "runs" not in data:
            rule = "is required with a [random] section: samples per grid point"
            raise SweepError("runs", None, rule)
        return _integer("runs", data["runs"], minimum=1), ()
    if "runs" in data:
        runs = _integer("runs", data["runs"], minimum=1)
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


# ----------------------------------------------------------------------------- expansion


def run_seed(sweep_seed: int, index: int) -> int:
    """Derived seed of run ``index``: ``SeedSequence(sweep_seed).spawn(n)[index]``'s first word."""
    child = np.random.SeedSequence(sweep_seed, spawn_key=(index,))
    return int(child.generate_state(1)[0])


def random_values(spec: SweepSpec) -> np.ndarray:
    """The ``[random]`` draws, shape (samples, n_random keys), row by row from the sweep seed."""
    rng = np.random.default_rng(spec.seed)
    if not spec.random:
        return np.empty((spec.samples, 0))
    lows = np.array([low for _, low, _ in spec.random])
    highs = np.array([high for _, _, high in spec.random])
    return rng.uniform(lows, highs, size=(spec.samples, len(spec.random)))


def expand(spec: SweepSpec) -> tuple[RunSpec, ...]:
    """Every run of the sweep, in index order: index = sample x G + grid point."""
    draws = random_values(spec)
    grid_keys = [k for k, _ in spec.grid]
    points = list(itertools.product(*(values for _, values in spec.grid)))
    random_keys = [k for k, _, _ in spec.random]
    runs = []
    for sample in range(spec.samples):
        drawn = [float(v) for v in draws[sample]]
        for g, point in enumerate(points):
            index = sample * len(points) + g
            swept = (*zip(grid_keys, point, strict=True), *zip(random_keys, drawn, strict=True))
            seed = run_seed(spec.seed, index)
            overrides = (*spec.fixed, *swept, ("seed", seed))
            runs.append(RunSpec(index, seed, str(spec.base), tuple(swept), overrides))
    return tuple(runs)


def check_runs(spec: SweepSpec, runs: Sequence[RunSpec]) -> list[Scenario]:
    """Load every run's scenario (cheap, no simulation) so a bad key or value fails before any run;
    returns them in run order.

    A ``ScenarioError`` from the loader is re-raised as ``SweepError`` naming the sweep section the
    offending key came from (``grid.controller.rate_hz = 0.0: must be > 0``).
    """
    from twin.scenario import load_scenario

    sections = {k: "set" for k, _ in spec.fixed}
    sections.update({k: "grid" for k, _ in spec.grid})
    sections.update({k: "random" for k, _, _ in spec.random})
    scenarios = []
    for run in runs:
        try:
            scenarios.append(load_scenario(spec.base, run.override_map()))
        except ScenarioError as error:
            section = sections.get(error.key)
            if section is not None:
                key, where = f"{section}.{error.key}", f"run {run.index}"
            else:
                shown = ", ".join(f"{k} = {toml_value(v)}" for k, v in run.swept)
                key, where = error.key, f"run {run.index}" + (f": {shown}" if shown else "")
            raise SweepError(key, error.value, f"{error.rule} ({where})") from None
    return scenarios


def toml_value(value: Any) -> str:
    """A value as one line of TOML, as ``--set key=<text>`` parses it back (``1.5``, ``"cw"``)."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = ", ".join(f"{tomli_w.dumps({k: 0}).partition('=')[0].strip()} = {toml_value(v)}"
                          for k, v in value.items())
        return "{" + items + "}"
    return tomli_w.dumps({"v": value}).partition("=")[2].strip()
