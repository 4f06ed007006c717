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

The code is in ``model`` (the values), ``parse`` (the file, its keys and bounds) and ``expand``
(the runs and their check); this module gathers their public names.
"""

from twin.errors import SweepError
from twin.sweeps.expand import check_runs, expand, random_values, run_seed
from twin.sweeps.model import DERIVED_KEYS, SECTIONS, SWEEP_KEYS, RunSpec, SweepSpec, toml_value
from twin.sweeps.parse import MAX_GRID_VALUES, MAX_RUNS, load_sweep, parse_sweep

__all__ = [
    "DERIVED_KEYS",
    "MAX_GRID_VALUES",
    "MAX_RUNS",
    "SECTIONS",
    "SWEEP_KEYS",
    "RunSpec",
    "SweepError",
    "SweepSpec",
    "check_runs",
    "expand",
    "load_sweep",
    "parse_sweep",
    "random_values",
    "run_seed",
    "toml_value",
]
