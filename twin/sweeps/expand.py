"""A sweep's expansion into one ``RunSpec`` per run, and the check of every run's scenario.

Run ``i`` (sample ``s = i // G``, grid point ``g = i % G``) gets the seed
``SeedSequence(seed, spawn_key=(i,)).generate_state(1)[0]``; the random values are drawn once, row
by row, from ``numpy.random.default_rng(seed)`` (see ``twin.sweeps.spec``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.errors import ScenarioError, SweepError
from twin.scenario import Scenario
from twin.sweeps.model import RunSpec, SweepSpec, toml_value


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


EXACT_CHECK_RUNS = 5_000
"""Up to this many runs every run is checked (about 1 ms each); above, ``probe_runs``."""
MAX_CORNER_KEYS = 10
"""Up to this many ``[random]`` keys every corner of their box is probed (2^k corners)."""


@dataclass(frozen=True)
class Probe:
    """One scenario ``check_runs`` validates: a run, or a corner of the ``[random]`` box at a
    grid point; ``where`` is how an error names it."""

    run: RunSpec
    where: str


def probe_runs(spec: SweepSpec, runs: Sequence[RunSpec]) -> list[Probe]:
    """What ``check_runs`` validates: every run when there are at most ``EXACT_CHECK_RUNS`` (or
    no ``[random]``, or the probes below would be as many); else every grid point at sample 0's
    draws and at every corner of the ``[random]`` box (its lows and the largest values below its
    highs: draws are on [low, high)), G x (1 + 2^k) scenarios for G grid points and k keys
    (with more than ``MAX_CORNER_KEYS`` keys, the all-low and all-high corners).

    A rule that holds at every corner holds everywhere in the box when it is an interval on one
    key or linear in several (the ranges of ``bounds``, the signs, Assumption 1's r_d > r_a >
    r_s and r_d < r_s + r_a); one that is not (a rate whose period must divide the physics step,
    a start outside the safety circle from a random x/y box) may fail inside: that run is then
    refused when it loads and recorded as a failed row, never run (``check_note`` says so).
    """
    exact = [Probe(run, f"run {run.index}") for run in runs]
    if len(runs) <= EXACT_CHECK_RUNS or not spec.random:
        return exact
    box = [(low, math.nextafter(high, low)) for _, low, high in spec.random]
    if len(box) <= MAX_CORNER_KEYS:
        corners = list(itertools.product(*box))
    else:
        corners = [tuple(b[0] for b in box), tuple(b[1] for b in box)]
    points = spec.grid_points
    if points * (1 + len(corners)) >= len(runs):
        return exact
    keys = [k for k, _, _ in spec.random]
    probes = exact[:points]
    for g in range(points):
        grid_part = runs[g].swept[: len(spec.grid)]
        for corner in corners:
            swept = (*grid_part, *zip(keys, corner, strict=True))
            run = RunSpec(g, runs[g].seed, runs[g].base, swept,
                          (*spec.fixed, *swept, ("seed", runs[g].seed)))
            probes.append(Probe(run, f"grid point {g} with [random] at a corner of its ranges"))
    return probes


def check_note(spec: SweepSpec, runs: Sequence[RunSpec]) -> str | None:
    """What ``check_runs`` checked, when it is not every run."""
    probes = len(probe_runs(spec, runs))
    if probes == len(runs):
        return None
    return (f"{len(runs)} runs: checked every grid point at the ends and corners of the "
            f"[random] ranges ({probes} scenarios); a run whose values fail a rule only inside "
            "a range is refused when it loads and recorded as a failed row")


def check_runs(spec: SweepSpec, runs: Sequence[RunSpec]) -> Scenario | None:
    """Load every run's scenario (cheap, no simulation; ``probe_runs`` for a large sweep) so a bad
    key or value fails before any run; returns the first run's (None for no runs). Each is
    ``validate`` of the base with its overrides, which is what ``load_scenario`` does per run;
    the base file is read and its ``[set]`` applied once, per run only the sections its swept
    keys touch are copied (``apply_in_place``), and no run's scenario is kept.

    A ``ScenarioError`` from the loader is re-raised as ``SweepError`` naming the sweep section the
    offending key came from (``grid.controller.rate_hz = 0.0: must be > 0``).
    """
    from twin.scenario import apply_overrides, read_toml, validate
    from twin.scenario.overrides import apply_in_place, touched_sections

    sections = {k: "set" for k, _ in spec.fixed}
    sections.update({k: "grid" for k, _ in spec.grid})
    sections.update({k: "random" for k, _, _ in spec.random})
    touched = touched_sections([*spec.swept_keys, "seed"])
    probes = probe_runs(spec, runs)
    first = None
    try:
        base = apply_overrides(read_toml(spec.base), dict(spec.fixed))  # once for every run
    except ScenarioError as error:
        raise _sweep_error(error, sections, probes[0] if probes else None) from None
    for probe in probes:
        try:
            swept = dict(probe.run.overrides[len(spec.fixed):])
            scenario = validate(apply_in_place(_copy_touched(base, touched), swept),
                                source=str(spec.base))
        except ScenarioError as error:
            raise _sweep_error(error, sections, probe) from None
        first = scenario if first is None else first
    return first


def _copy_touched(base: dict[str, Any], touched: frozenset[str]) -> dict[str, Any]:
    """``base`` with a fresh copy of each section in ``touched`` (a params table too), the
    others shared: what ``apply_in_place`` changes is a copy, ``validate`` copies the rest."""
    merged = dict(base)
    for name in touched:
        table = merged.get(name)
        if name and isinstance(table, dict):
            merged[name] = dict(table)
            if isinstance(table.get("params"), dict):
                merged[name]["params"] = dict(table["params"])
    return merged


def _sweep_error(error: ScenarioError, sections: dict[str, str], probe: Probe | None
                 ) -> SweepError:
    section = sections.get(error.key)
    where = probe.where if probe is not None else "run 0"
    if section is not None:
        key = f"{section}.{error.key}"
    else:
        shown = ", ".join(f"{k} = {toml_value(v)}" for k, v in probe.run.swept) if probe else ""
        key, where = error.key, where + (f": {shown}" if shown else "")
    return SweepError(key, error.value, f"{error.rule} ({where})")
