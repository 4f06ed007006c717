"""Sweep files: parsing, every validation rule, expansion into runs, derived seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import tomllib

from twin.errors import ScenarioError, ScenarioFileError
from twin.paths import DEFAULT_SCENARIO, SCENARIOS_DIR
from twin.sweeps.spec import (
    SweepError,
    check_runs,
    expand,
    load_sweep,
    parse_sweep,
    run_seed,
    toml_value,
)

BASE = str(DEFAULT_SCENARIO)


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def sweep(tmp_path: Path, body: str, head: str = f'base = "{BASE}"\n') -> Path:
    return write(tmp_path, head + body)


def test_total_runs_is_samples_times_grid(tmp_path):
    path = sweep(tmp_path, """runs = 4
seed = 7
[grid]
"controller.kappa" = [0.01, 0.05]
"controller.rate_hz" = [25.0, 50.0, 100.0]
[random]
"robot.range_m" = [0.8, 1.5]
""")
    spec = load_sweep(path)
    runs = expand(spec)
    assert spec.total_runs == 24 == len(runs)
    assert [r.index for r in runs] == list(range(24))
    assert spec.swept_keys == ("controller.kappa", "controller.rate_hz", "robot.range_m")
    # sample-major: the first 6 runs share one random draw and walk the grid, first key slowest
    assert len({r.swept[2][1] for r in runs[:6]}) == 1
    assert [r.swept[0][1] for r in runs[:6]] == [0.01, 0.01, 0.01, 0.05, 0.05, 0.05]
    assert [r.swept[1][1] for r in runs[:3]] == [25.0, 50.0, 100.0]
    assert runs[6].swept[2][1] != runs[0].swept[2][1]


def test_grid_alone_without_random_ignores_runs_with_a_note(tmp_path):
    path = sweep(tmp_path, 'runs = 200\n[grid]\n"controller.kappa" = [0.01, 0.02, 0.05]\n')
    spec = load_sweep(path)
    assert spec.total_runs == 3
    assert spec.notes and "ignored" in spec.notes[0]


def test_empty_random_table_repeats_the_grid_with_fresh_seeds(tmp_path):
    path = sweep(tmp_path, 'runs = 5\n[grid]\n"controller.kappa" = [0.01, 0.05]\n[random]\n')
    runs = expand(load_sweep(path))
    assert len(runs) == 10
    assert len({r.seed for r in runs}) == 10


def test_no_grid_no_random_is_one_run(tmp_path):
    runs = expand(load_sweep(sweep(tmp_path, "seed = 3\n")))
    assert len(runs) == 1 and runs[0].swept == ()
    assert runs[0].overrides == (("seed", run_seed(3, 0)),)


def test_seed_is_a_pure_function_of_sweep_seed_and_index():
    children = np.random.SeedSequence(7).spawn(50)
    assert [run_seed(7, i) for i in range(50)] == [int(c.generate_state(1)[0]) for c in children]
    assert run_seed(7, 3) != run_seed(8, 3)


def test_expansion_is_deterministic_and_random_values_in_bounds(tmp_path):
    path = sweep(tmp_path, """runs = 50
seed = 11
[random]
"robot.range_m" = [0.8, 1.5]
"robot.bearing_deg" = [10.0, 170.0]
""")
    first, second = expand(load_sweep(path)), expand(load_sweep(path))
    assert first == second
    ranges = [r.swept[0][1] for r in first]
    bearings = [r.swept[1][1] for r in first]
    assert all(0.8 <= v < 1.5 for v in ranges) and all(10.0 <= v < 170.0 for v in bearings)
    assert len(set(ranges)) == 50


def test_random_draws_do_not_depend_on_later_keys_order_of_samples(tmp_path):
    """Adding samples appends runs; the first runs keep their values and seeds."""
    body = 'seed = 2\n[random]\n"robot.range_m" = [1, 2]\n'
    small = expand(load_sweep(sweep(tmp_path, "runs = 3\n" + body)))
    big = expand(load_sweep(write(tmp_path, f'base = "{BASE}"\nruns = 6\n' + body, "big.toml")))
    assert big[:3] == small


def test_overrides_carry_set_then_swept_then_seed(tmp_path):
    path = sweep(tmp_path, """[set]
duration_s = 5.0
controller.jitter_s = 0.001
[grid]
"controller.kappa" = [0.02]
""")
    run = expand(load_sweep(path))[0]
    keys = [k for k, _ in run.overrides]
    assert keys == ["duration_s", "controller.jitter_s", "controller.kappa", "seed"]
    assert run.override_map()["seed"] == run.seed


def test_bare_dotted_and_nested_keys_flatten(tmp_path):
    body = "[grid]\ncontroller.kappa = [0.01, 0.02]\n[grid.mocap]\nlatency_s = [0.0, 0.01]\n"
    path = sweep(tmp_path, body)
    assert load_sweep(path).swept_keys == ("controller.kappa", "mocap.latency_s")


def test_base_is_relative_to_the_sweep_file():
    spec = load_sweep(SCENARIOS_DIR / "sweeps" / "kappa_threshold.toml")
    assert spec.base == DEFAULT_SCENARIO.resolve()


@pytest.mark.parametrize(
    ("body", "key", "rule"),
    [
        ("[grids]\n", "grids", "unknown key or section"),
        ("[grid]\n\"controller.kappa\" = []\n", "grid.controller.kappa", "at least one value"),
        ("[grid]\n\"controller.kappa\" = 0.01\n", "grid.controller.kappa", "must be a list"),
        ("[grid]\n\"controller.kappa\" = [0.01, 0.01]\n", "grid.controller.kappa", "distinct"),
        ("runs = 3\n[random]\n\"robot.range_m\" = [1.5, 1.0]\n", "random.robot.range_m",
         "low must not exceed high"),
        ("runs = 3\n[random]\n\"robot.range_m\" = [1.0]\n", "random.robot.range_m", "[low, high]"),
        ("runs = 3\n[random]\n\"robot.range_m\" = [1.0, \"x\"]\n", "random.robot.range_m",
         "numbers"),
        ("runs = 3\n[random]\n\"robot.range_m\" = [1.0, nan]\n", "random.robot.range_m", "finite"),
        ("[random]\n\"robot.range_m\" = [1.0, 2.0]\n", "runs", "is required"),
        ("runs = 0\n[random]\n", "runs", ">= 1"),
        ("runs = 2.5\n[random]\n", "runs", "integer"),
        ("seed = -1\n", "seed", ">= 0"),
        ("seed = true\n", "seed", "integer"),
        ("[set]\nseed = 4\n", "set.seed", "derived"),
        ("[grid]\nseed = [1, 2]\n", "grid.seed", "derived"),
        ("[set]\n\"controller.kappa\" = 0.02\n[grid]\n\"controller.kappa\" = [0.01]\n",
         "grid.controller.kappa", "already given in [set]"),
        ("set = 3\n", "set", "must be a table"),
        ("name = \"\"\n", "name", "non-empty"),
    ],
)
def test_structural_errors_name_key_value_and_rule(tmp_path, body, key, rule):
    with pytest.raises(SweepError) as info:
        load_sweep(sweep(tmp_path, body))
    assert info.value.key == key
    assert rule in info.value.rule
    assert isinstance(info.value, ScenarioError)
    assert str(info.value).startswith(f"{key} = ")


def test_missing_and_unknown_base(tmp_path):
    with pytest.raises(SweepError) as info:
        load_sweep(sweep(tmp_path, "seed = 1\n", head=""))
    assert info.value.key == "base"
    with pytest.raises(SweepError) as info:
        load_sweep(sweep(tmp_path, "", head='base = "nowhere.toml"\n'))
    assert info.value.key == "base" and info.value.value == "nowhere.toml"


def test_unreadable_and_invalid_toml_are_file_errors(tmp_path):
    with pytest.raises(ScenarioFileError):
        load_sweep(tmp_path / "absent.toml")
    with pytest.raises(ScenarioFileError):
        load_sweep(write(tmp_path, "base = \n"))


@pytest.mark.parametrize(
    ("body", "key", "rule"),
    [
        ("[set]\n\"controller.gain\" = 1.0\n", "set.controller.gain", "unknown key"),
        ("[grid]\n\"robot.colour\" = [1, 2]\n", "grid.robot.colour", "unknown key"),
        ("[grid]\n\"controller.rate_hz\" = [50.0, 0.0]\n", "grid.controller.rate_hz", "> 0"),
        ("[grid]\n\"controller.rate_hz\" = [40.0]\n", "physics.timestep_s", "whole number"),
        ("runs = 2\n[random]\n\"controller.kappa\" = [-1.0, -0.5]\n", "random.controller.kappa",
         "> 0"),
        ("[grid]\n\"controller.law\" = [\"blf\", \"pid\"]\n", "grid.controller.law", "blf"),
    ],
)
def test_every_run_is_checked_against_the_scenario_loader(tmp_path, body, key, rule):
    spec = load_sweep(sweep(tmp_path, body))
    with pytest.raises(SweepError) as info:
        check_runs(spec, expand(spec))
    assert info.value.key == key
    assert rule in info.value.rule
    assert "(run " in info.value.rule


def test_valid_sweep_passes_the_check(tmp_path):
    spec = load_sweep(sweep(tmp_path, 'runs = 3\n[random]\n"robot.range_m" = [0.8, 1.5]\n'))
    check_runs(spec, expand(spec))


def test_shipped_sweeps_parse_and_check():
    paths = sorted((SCENARIOS_DIR / "sweeps").glob("*.toml"))
    assert len(paths) >= 4
    for path in paths:
        spec = load_sweep(path)
        check_runs(spec, expand(spec))
        assert spec.total_runs >= 100, path.name


@pytest.mark.parametrize("value", [1.2345678901234567, 0.1, 50, True, "cw", [1, 2.5], -0.0])
def test_toml_value_round_trips_through_set_parsing(value):
    text = toml_value(value)
    assert "\n" not in text
    assert tomllib.loads(f"v = {text}")["v"] == value


def test_parse_sweep_accepts_a_mapping(tmp_path):
    spec = parse_sweep({"base": BASE, "grid": {"controller.kappa": [0.01]}}, tmp_path / "x.toml")
    assert spec.name == "x" and spec.total_runs == 1
