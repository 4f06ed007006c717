"""A sweep's expansion into one ``RunSpec`` per run, and the check of every run's scenario.

Run ``i`` (sample ``s = i // G``, grid point ``g = i % G``) gets the seed
``SeedSequence(seed, spawn_key=(i,)).generate_state(1)[0]``; the random values are drawn once, row
by row, from ``numpy.random.default_rng(seed)`` (see ``twin.sweep.spec``).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from twin.errors import ScenarioError, SweepError
from twin.scenario import Scenario
from twin.sweep.model import RunSpec, SweepSpec, toml_value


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
    returns them in run order. The base file is read once; each run is ``validate`` of the base
    with its overrides, which is what ``load_scenario`` does per run.

    A ``ScenarioError`` from the loader is re-raised as ``SweepError`` naming the sweep section the
    offending key came from (``grid.controller.rate_hz = 0.0: must be > 0``).
    """
    from twin.scenario import apply_overrides, read_toml, validate

    raw = read_toml(spec.base)  # once: every run is the base file plus its overrides
    sections = {k: "set" for k, _ in spec.fixed}
    sections.update({k: "grid" for k, _ in spec.grid})
    sections.update({k: "random" for k, _, _ in spec.random})
    scenarios = []
    for run in runs:
        try:
            merged = apply_overrides(raw, run.override_map())
            scenarios.append(validate(merged, source=str(spec.base)))
        except ScenarioError as error:
            section = sections.get(error.key)
            if section is not None:
                key, where = f"{section}.{error.key}", f"run {run.index}"
            else:
                shown = ", ".join(f"{k} = {toml_value(v)}" for k, v in run.swept)
                key, where = error.key, f"run {run.index}" + (f": {shown}" if shown else "")
            raise SweepError(key, error.value, f"{error.rule} ({where})") from None
    return scenarios
