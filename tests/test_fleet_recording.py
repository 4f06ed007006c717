"""A fleet's recordings (issue 25, docs/fleet.md): robots/<name>/trace.csv, fleet.csv, one
run.rrd and one run.mcap with an entity tree per robot, read back whole or damaged.

The blocks are synthetic and follow the fleet loop's contract: each robot's blocks (its own tick
times, its own law columns), interleaved between robots, each robot's in time order, and the pair
blocks (``block.robot == PAIRS``) at the MoCap capture instants.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.recording_fixtures import (
    GEOMETRY,
    NS_PER_S,
    SCENARIO,
    blocks,
    synthetic_columns,
    synthetic_events,
)
from twin.recording import run_folder
from twin.trace.columns import PAIR_COLUMNS, PAIRS, Event, RunInfo, TraceBlock, pair_column

NAMES = ("khepera_a", "khepera_b")
LAW = {"khepera_a": (), "khepera_b": ("h",)}
CAPTURE_HZ = 100.0


def fleet_info(duration_s: float, names: tuple[str, ...] = NAMES) -> RunInfo:
    scenario = dict(SCENARIO, name="fleet_synthetic", duration_s=duration_s,
                    fleet={"contact_distance_m": 0.14},
                    robots=[{"name": n} for n in names])
    return RunInfo(name="fleet_synthetic", seed=3, duration_s=duration_s, scenario=scenario,
                   geometry=dict(GEOMETRY), recording_id="fleet-test", law_columns=(),
                   robots=names, robot_law_columns={n: LAW.get(n, ()) for n in names})


def robot_columns(duration_s: float, index: int, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Robot ``index``: the synthetic unicycle turned by 2 pi index / N about H, its ticks 3 ms
    later per index (its own clock), and its law columns."""
    cols = synthetic_columns(duration_s, seed=3 + index)
    angle = 2 * math.pi * index / len(names)
    c, s = math.cos(angle), math.sin(angle)
    x, y = cols["x_m"].copy(), cols["y_m"].copy()
    cols["x_m"], cols["y_m"] = c * x - s * y, s * x + c * y
    cols["heading_rad"] = (cols["heading_rad"] + angle) % (2 * math.pi)
    cols["t_ns"] = cols["t_ns"] + 3_000_000 * index
    cols["t_s"] = cols["t_ns"] / 1e9
    for law in LAW.get(names[index], ()):
        cols[f"law_{law}"] = cols["eta"] * 2.0
    return cols


def pair_rows(robots: dict[str, dict[str, np.ndarray]], duration_s: float) -> dict[str, np.ndarray]:
    """Centre distances of every pair at the capture instants (positions interpolated)."""
    names = tuple(robots)
    t_ns = np.arange(0, round(duration_s * CAPTURE_HZ)) * round(NS_PER_S / CAPTURE_HZ)
    xy = {n: (np.interp(t_ns, c["t_ns"], c["x_m"]), np.interp(t_ns, c["t_ns"], c["y_m"]))
          for n, c in robots.items()}
    out: dict[str, np.ndarray] = {"t_ns": t_ns.astype(np.int64), "t_s": t_ns / 1e9}
    pairs = {pair_column(a, b): np.hypot(xy[a][0] - xy[b][0], xy[a][1] - xy[b][1])
             for i, a in enumerate(names) for b in names[i + 1:]}
    out["min_distance_m"] = np.min(np.vstack(list(pairs.values())), axis=0)
    out.update(pairs)
    assert tuple(out)[:3] == PAIR_COLUMNS
    return out


def fleet_blocks(duration_s: float, names: tuple[str, ...] = NAMES,
                 stop_s: float | None = None) -> tuple[list[TraceBlock], dict[str, Any]]:
    """The interleaved blocks of a fleet run, and per robot its columns and events."""
    robots = {n: robot_columns(duration_s, i, names) for i, n in enumerate(names)}
    per_robot = {}
    for name, cols in robots.items():
        events = synthetic_events(cols)
        stop = None if stop_s is None else int(np.searchsorted(cols["t_s"], stop_s))
        per_robot[name] = [dataclasses.replace(b, robot=name)
                           for b in blocks(cols, events, stop=stop)]
    pairs = pair_rows(robots, duration_s if stop_s is None else stop_s)
    pair_blocks = [dataclasses.replace(b, robot=PAIRS, events=())
                   for b in blocks(pairs, [], stop=None)]
    out: list[TraceBlock] = []
    for k in range(max(len(v) for v in per_robot.values())):
        for name in names:
            if k < len(per_robot[name]):
                out.append(per_robot[name][k])
        if k < len(pair_blocks):
            out.append(pair_blocks[k])
    out += pair_blocks[k + 1:]
    return out, {"columns": robots, "pairs": pairs, "blocks": per_robot}


def fleet_summary(parts: dict[str, Any], status: str = "ok") -> dict[str, Any]:
    robots = {name: {"status": status, "ticks": sum(b.stop - b.start for b in bs),
                     "min_range_m": float(min(b.columns["range_m"].min() for b in bs))}
              for name, bs in parts["blocks"].items()}
    pairs = parts["pairs"]
    return {"scenario": "fleet_synthetic", "seed": 3, "status": status, "error": None,
            "min_range_m": min(r["min_range_m"] for r in robots.values()),
            "fleet": {"robots": list(robots), "min_robot_distance_m":
                      float(pairs["min_distance_m"].min()), "contact_distance_m": 0.14,
                      "touched": False, "contact_time_s": None},
            "robots": robots}


def drive_fleet(sinks: list, duration_s: float, names: tuple[str, ...] = NAMES,
                ) -> tuple[dict[str, Any], dict[str, Any]]:
    info = fleet_info(duration_s, names)
    parts_blocks, parts = fleet_blocks(duration_s, names)
    for sink in sinks:
        sink.open(info)
    for block in parts_blocks:
        for sink in sinks:
            sink.write(block)
    summary = fleet_summary(parts)
    for sink in sinks:
        sink.close(summary)
    return parts, summary


def write_folder(out: Path, duration_s: float = 12.0, recorder: str = "inline",
                 names: tuple[str, ...] = NAMES) -> tuple[dict[str, Any], dict[str, Any]]:
    """A whole fleet run folder: scenario.toml, summary.json, the fleet's files."""
    out.mkdir(parents=True, exist_ok=True)
    sinks = run_folder.fleet_sinks(out, True, names, recorder=recorder)
    parts, summary = drive_fleet(sinks, duration_s, names)
    import tomli_w

    (out / "scenario.toml").write_text(tomli_w.dumps(dict(fleet_info(duration_s, names).scenario)))
    run_folder.write_summary(out, summary)
    return parts, summary


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, dict]:
    out = tmp_path_factory.mktemp("fleet") / "run"
    parts, summary = write_folder(out)
    return out, parts, summary


# ------------------------------------------------------------------------------ CSV
def test_fleet_csv_files_hold_each_robots_rows_and_the_pairs(fleet_dir) -> None:
    from twin.recording.csv_sink import read_trace_csv
    from twin.recording.fleet_csv import read_fleet_csv

    out, parts, _ = fleet_dir
    for name in NAMES:
        trace = read_trace_csv(out / "robots" / name / "trace.csv")
        cols = parts["columns"][name]
        assert np.array_equal(trace["t_ns"], cols["t_ns"])
        assert np.array_equal(trace["x_m"], cols["x_m"])
        assert [k for k in trace if k.startswith("law_")] == [f"law_{n}" for n in LAW[name]]
    pairs = read_fleet_csv(out / "fleet.csv")
    header = (out / "fleet.csv").read_text().splitlines()[0].split(",")
    assert header == [*PAIR_COLUMNS, pair_column(*NAMES)]
    assert np.array_equal(pairs["t_ns"], parts["pairs"]["t_ns"])
    assert np.array_equal(pairs["min_distance_m"], parts["pairs"]["min_distance_m"])
    assert not (out / "trace.csv").exists()


def test_a_block_of_an_unknown_robot_is_refused(tmp_path: Path) -> None:
    from twin.recording.fleet_csv import FleetCsvSink, UnknownRobotError

    sink = FleetCsvSink(tmp_path)
    sink.open(fleet_info(2.0))
    bs, _ = fleet_blocks(2.0)
    with pytest.raises(UnknownRobotError, match="'khepera_z'"):
        sink.write(dataclasses.replace(bs[0], robot="khepera_z"))
    sink.close(None)


def test_fleet_sinks_refuse_one_robot(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least 2"):
        run_folder.fleet_sinks(tmp_path, False, ("solo",))
