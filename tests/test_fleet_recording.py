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
from twin.trace.columns import PAIR_COLUMNS, PAIRS, RunInfo, TraceBlock, pair_column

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
    longer = synthetic_columns(duration_s + 0.8 * index, seed=3 + index)
    cols = {name: values[40 * index:] for name, values in longer.items()}
    for name in ("t_ns", "t_s"):  # robot i starts where robot 0 is at 0.8 s i (distinct curves)
        cols[name] = longer[name][:len(cols[name])]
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


# ------------------------------------------------------------------------------ run.rrd
def test_run_rrd_has_a_tree_per_robot_and_series_equal_to_the_traces(fleet_dir) -> None:
    from twin.recording.readback import read_rrd, rrd_columns, rrd_series

    out, parts, summary = fleet_dir
    report = read_rrd(out / "run.rrd")
    assert not report.truncated and report.has_blueprint and report.summary == summary
    assert report.info["robots"] == list(NAMES)
    for name in NAMES:
        cols = parts["columns"][name]
        n = len(cols["t_ns"])
        for leaf in ("pose", "trail"):
            assert report.entities[f"/world/robots/{name}/{leaf}"].rows == n
        for static in ("pose/body", "pose/heading"):
            assert report.entities[f"/world/robots/{name}/{static}"].static_rows >= 1
        t, values = rrd_series(out / "run.rrd", f"/plots/range/{name}")
        assert np.array_equal(t, cols["t_ns"]) and np.array_equal(values[:, 0], cols["range_m"])
        _, xy = rrd_columns(out / "run.rrd", f"/world/robots/{name}/pose",
                            "Transform3D:translation")
        assert np.allclose([row[0][0] for row in xy], cols["x_m"])
    t, values = rrd_series(out / "run.rrd", "/plots/robot_distance/min")
    assert np.array_equal(t, parts["pairs"]["t_ns"])
    assert np.array_equal(values[:, 0], parts["pairs"]["min_distance_m"])
    _, contact = rrd_series(out / "run.rrd", "/plots/robot_distance/contact")
    assert np.all(contact == 0.14)
    _, refs = rrd_series(out / "run.rrd", "/plots/range/refs")
    assert refs.shape[1] == 3 and np.allclose(refs[0], [1.0, 0.7, 0.4])
    assert "/world/robot" not in report.entities and "/plots/range" not in report.entities


def test_run_rrd_events_name_their_robot(fleet_dir) -> None:
    from twin.recording.readback import read_mcap, read_rrd

    out, parts, _ = fleet_dir
    expected = sorted((e.t_ns, name) for name, bs in parts["blocks"].items()
                      for b in bs for e in b.events)
    for report in (read_rrd(out / "run.rrd"), read_mcap(out / "run.mcap")):
        got = sorted((e.t_ns, e.message.split(":")[0]) for e in report.events)
        assert got == expected and len(got) > 0


def test_robot_colours_are_distinct_and_apart_from_the_circles() -> None:
    from twin.recording import AUXILIARY_RGB, DESIRED_RGB, ROBOT_PALETTE, SAFETY_RGB

    colours = [rgb for _, rgb in ROBOT_PALETTE]
    assert len(set(colours)) == len(colours)
    for rgb in colours:
        for circle in (DESIRED_RGB, AUXILIARY_RGB, SAFETY_RGB):
            assert sum(abs(a - b) for a, b in zip(rgb, circle, strict=True)) > 90


# ------------------------------------------------------------------------------ run.mcap
def test_run_mcap_has_topics_per_robot_tf_per_robot_and_the_distances(fleet_dir) -> None:
    from twin.recording.readback import iter_mcap_messages, read_mcap

    out, parts, _ = fleet_dir
    report = read_mcap(out / "run.mcap")
    assert not report.truncated and "summary" in report.metadata
    for name in NAMES:
        n = len(parts["columns"][name]["t_ns"])
        assert report.channels[f"/robots/{name}/metrics"].messages == n
        assert {f"/robots/{name}/{leaf}" for leaf in ("scene", "trail", "points")} <= set(
            report.channels)
    children: dict[str, list[float]] = {}
    for _topic, _t, message in iter_mcap_messages(out / "run.mcap", ("/tf",)):
        for tf in message.transforms:
            assert tf.parent_frame_id == "world"
            children.setdefault(tf.child_frame_id, []).append(tf.translation.x)
    assert set(children) == set(NAMES)
    for name in NAMES:
        assert np.allclose(children[name], parts["columns"][name]["x_m"])
    topic = "/robots/khepera_b/metrics"
    metrics = [m for _, _, m in iter_mcap_messages(out / "run.mcap", (topic,))]
    assert np.allclose([m.law_h for m in metrics], parts["columns"]["khepera_b"]["law_h"])
    distances = [m for _, _, m in iter_mcap_messages(out / "run.mcap", ("/fleet/distances",))]
    assert np.allclose([m.min_distance_m for m in distances], parts["pairs"]["min_distance_m"])
    column = pair_column(*NAMES)
    assert np.allclose([getattr(m, column) for m in distances], parts["pairs"][column])


# ------------------------------------------------------------------------------ recorder child
def test_the_recorder_process_writes_the_same_files_as_inline(tmp_path: Path) -> None:
    from twin.recording.csv_sink import read_trace_csv
    from twin.recording.readback import read_mcap, read_rrd

    inline, proc = tmp_path / "inline", tmp_path / "proc"
    write_folder(inline, 6.0, "inline")
    write_folder(proc, 6.0, "process")
    for name in ("fleet.csv", *(f"robots/{n}/trace.csv" for n in NAMES)):
        assert (proc / name).read_bytes() == (inline / name).read_bytes(), name
    assert read_trace_csv(proc / "robots/khepera_b/trace.csv")["law_h"].size > 0
    a, b = read_rrd(inline / "run.rrd"), read_rrd(proc / "run.rrd")
    assert {k: v.rows for k, v in a.entities.items()} == {k: v.rows for k, v in b.entities.items()}
    m, p = read_mcap(inline / "run.mcap"), read_mcap(proc / "run.mcap")
    assert {k: c.messages for k, c in m.channels.items()} == {
        k: c.messages for k, c in p.channels.items()}


def test_the_wire_carries_block_robot() -> None:
    from twin.recording.recorder_wire import block_layout, pack_block, unpack_block

    bs, _ = fleet_blocks(2.0)
    for block in bs[:3]:
        back = unpack_block(pack_block(block, block_layout(block)), block_layout(block))
        assert back.robot == block.robot and back.robot in (*NAMES, PAIRS)
        assert tuple(back.columns) == tuple(block.columns)
        for k in block.columns:  # NaN equal to NaN
            np.testing.assert_array_equal(back.columns[k], block.columns[k])
    old = pack_block(bs[0], block_layout(bs[0]))[:5]  # the child's own last block: no robot
    assert unpack_block(old, block_layout(bs[0])).robot == ""


# ------------------------------------------------------------------------------ inspect, damage
def test_a_whole_fleet_folder_is_whole(fleet_dir, capsys) -> None:
    from twin.cli import main
    from twin.recording.damage import find_damage
    from twin.recording.readback import read_run

    out, parts, _ = fleet_dir
    assert find_damage(out) == []
    report = read_run(out)
    assert report.problems == ()
    assert {n: t.rows for n, t in report.robots.items()} == {
        n: len(parts["columns"][n]["t_ns"]) for n in NAMES}
    assert report.fleet.rows == len(parts["pairs"]["t_ns"])
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "robots/khepera_a/trace.csv: 600 rows" in text and "fleet.csv: 1200 rows" in text
    assert "damage" not in text and "missing" not in text


def copy_folder(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_a_robot_trace_cut_short_is_damage(fleet_dir, tmp_path: Path, capsys) -> None:
    from twin.cli import main

    out = copy_folder(fleet_dir[0], tmp_path / "cut")
    trace = out / "robots" / "khepera_b" / "trace.csv"
    lines = trace.read_text().splitlines(keepends=True)
    trace.write_text("".join(lines[:-100]))
    assert main(["inspect", str(out)]) == 1
    text = capsys.readouterr().out
    assert (f"damage: {trace}: 500 rows, but summary.json reports 600 ticks (the file was cut)"
            in text)
    assert "500 rows" in text and "600 messages on /robots/khepera_b/metrics" in text


def test_a_missing_fleet_file_is_damage(fleet_dir, tmp_path: Path) -> None:
    from twin.recording.damage import find_damage

    out = copy_folder(fleet_dir[0], tmp_path / "missing")
    (out / "fleet.csv").unlink()
    (out / "robots" / "khepera_a" / "trace.csv").unlink()
    damage = find_damage(out)
    assert f"{out / 'fleet.csv'}: missing" in damage
    assert f"{out / 'robots/khepera_a/trace.csv'}: missing" in damage


def test_a_fleet_csv_cut_or_shuffled_is_damage(fleet_dir, tmp_path: Path) -> None:
    from twin.recording.damage_fleet import fleet_csv_damage

    out = copy_folder(fleet_dir[0], tmp_path / "pairs")
    path = out / "fleet.csv"
    text = path.read_text()
    path.write_text(text[:-7])
    assert any("the last row is cut off" in d for d in fleet_csv_damage(path, NAMES))
    lines = text.splitlines(keepends=True)
    path.write_text("".join([lines[0], lines[2], lines[1], *lines[3:]]))
    assert any("must strictly increase" in d for d in fleet_csv_damage(path, NAMES))
    path.write_text(text)
    assert fleet_csv_damage(path, NAMES) == []
    assert "the header is not" in fleet_csv_damage(path, ("khepera_a", "khepera_c"))[0]
    low = float(parts_min(text)) + 0.01
    assert "they disagree" in fleet_csv_damage(path, NAMES, low)[0]


def parts_min(text: str) -> float:
    return min(float(line.split(",")[2]) for line in text.splitlines()[1:])


def test_a_truncated_fleet_recording_is_damage(fleet_dir, tmp_path: Path) -> None:
    from twin.recording.damage import find_damage

    out = copy_folder(fleet_dir[0], tmp_path / "trunc")
    data = (out / "run.mcap").read_bytes()
    (out / "run.mcap").write_bytes(data[: len(data) // 2])
    assert any(d.startswith(f"{out / 'run.mcap'}: truncated") for d in find_damage(out))


# ------------------------------------------------------------------------------ plot, view
def test_twin_plot_on_a_fleet_folder_writes_the_fleet_figures(fleet_dir, tmp_path: Path,
                                                              capsys) -> None:
    from matplotlib.image import imread

    from twin.cli import main
    from twin.recording.plots_fleet import FLEET_FIGURE_NAMES

    out = copy_folder(fleet_dir[0], tmp_path / "plot")
    assert main(["plot", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / n) for n in FLEET_FIGURE_NAMES]
    for name in FLEET_FIGURE_NAMES:
        image = imread(out / name)
        assert image.shape[0] > 400 and image.std() > 0.05  # drawn, not blank
    assert not (out / "trajectory.png").exists()


def test_the_fleet_trajectory_draws_every_robot_in_its_colour(fleet_dir) -> None:
    from twin.recording import robot_colour
    from twin.recording.plots_fleet import load_fleet, plot_fleet_trajectory
    from twin.recording.plots_geometry import rgb01

    robots, _pairs, geometry, summary = load_fleet(fleet_dir[0])
    fig = plot_fleet_trajectory(robots, geometry, summary)
    lines = fig.axes[0].get_lines()
    for i, name in enumerate(NAMES):
        path = [ln for ln in lines if ln.get_label().startswith(name)]
        assert len(path) == 1 and path[0].get_color() == rgb01(robot_colour(i)[1])
        assert np.array_equal(path[0].get_xdata(), robots[name]["x_m"])


def test_the_view_blueprint_of_a_fleet_opens_on_either_tab(fleet_dir, tmp_path: Path) -> None:
    from twin.recording.screenshot import view_blueprint

    for tab in ("paper", "diagnostics"):
        path = view_blueprint(fleet_dir[0] / "run.rrd", tab, tmp_path / f"{tab}.rbl")
        assert path.stat().st_size > 1000


# ------------------------------------------------------------------------------ the folder
def test_the_folder_marker_lists_the_fleet_files(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from twin.recording.folder_claim import claim_folder, read_marker, release_folder

    scenario = SimpleNamespace(fleet=SimpleNamespace(names=NAMES))
    sums = run_folder.recordings(scenario)
    assert set(sums) >= {"fleet.csv", "run.rrd", "run.mcap", "robots/khepera_a/trace.csv",
                         "robots/khepera_b/trace.csv"}
    assert run_folder.recordings(SimpleNamespace(fleet=None)) == run_folder.RECORDINGS
    out = tmp_path / "claimed"
    claim_folder(out, run_folder.RUN_OUTPUTS, command="twin run", checksums=sums)
    write_folder(out, 2.0)
    release_folder(out)
    marker = read_marker(out)
    assert {"fleet.csv", "robots/khepera_a/trace.csv"} <= set(marker["files"])
    assert set(marker["checksums"]) >= {"fleet.csv", "robots/khepera_b/trace.csv", "run.rrd"}
    (out / "robots" / "notes.txt").write_text("mine")
    claim_folder(out, run_folder.RUN_OUTPUTS, overwrite=True, command="twin run")
    release_folder(out)
    assert not (out / "fleet.csv").exists() and not (out / "robots/khepera_a").exists()
    assert (out / "robots" / "notes.txt").read_text() == "mine"


def test_a_flipped_byte_in_a_robot_trace_is_caught_by_the_checksum(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from twin.recording.damage import find_damage
    from twin.recording.folder_claim import claim_folder, release_folder

    out = tmp_path / "sums"
    sums = run_folder.recordings(SimpleNamespace(fleet=SimpleNamespace(names=NAMES)))
    claim_folder(out, run_folder.RUN_OUTPUTS, command="twin run", checksums=sums)
    write_folder(out, 2.0)
    release_folder(out)
    assert find_damage(out) == []
    trace = out / "robots" / "khepera_a" / "trace.csv"
    text = trace.read_text()
    trace.write_text(text.replace("0.", "1.", 1) if "0." in text else text + " ")
    assert any(d.startswith(f"{trace}: corrupt") for d in find_damage(out))


# ------------------------------------------------------------------------------ N robots, moving H
def test_three_robots_get_three_trees_and_a_series_each(tmp_path: Path) -> None:
    from twin.recording.readback import read_mcap, read_rrd
    from twin.recording.rerun_fleet_layout import fleet_blueprint, fleet_panels, robots_key

    names = ("khepera1", "khepera2", "khepera3")
    out = tmp_path / "three"
    parts, _ = write_folder(out, 3.0, names=names)
    rrd, mcap = read_rrd(out / "run.rrd"), read_mcap(out / "run.mcap")
    for name in names:
        n = len(parts["columns"][name]["t_ns"])
        assert rrd.entities[f"/world/robots/{name}/pose"].rows == n
        assert rrd.entities[f"/plots/turn_rate/{name}"].rows == n
        assert mcap.channels[f"/robots/{name}/metrics"].messages == n
    header = (out / "fleet.csv").read_text().splitlines()[0]
    assert header.split(",")[3:] == ["distance_khepera1__khepera2_m",
                                     "distance_khepera1__khepera3_m",
                                     "distance_khepera2__khepera3_m"]
    info = fleet_info(3.0, names)
    assert robots_key(names) == "khepera1 blue, khepera2 magenta, khepera3 cyan"
    blueprint = fleet_blueprint(info, fleet_panels(info), 0.14)
    assert blueprint is not None


def test_a_moving_target_is_drawn_once_from_the_first_robot(tmp_path: Path) -> None:
    from twin.recording.readback import iter_mcap_messages, read_mcap, read_rrd, rrd_columns

    names = NAMES
    info = fleet_info(3.0, names)
    scenario = dict(info.scenario, target={"x_m": 0.0, "y_m": 0.0, "motion": "constant_velocity",
                                           "velocity_mps": [0.05, 0.0]})
    info = dataclasses.replace(info, scenario=scenario)
    bs, parts = fleet_blocks(3.0, names)
    for cols in parts["columns"].values():  # H moves along +x at 0.05 m/s (the trace says so)
        cols["target_x_m"][:] = 0.05 * cols["t_s"]
    sinks = run_folder.fleet_sinks(tmp_path, True, names, recorder="inline")
    for sink in sinks:
        sink.open(info)
    for block in bs:
        for sink in sinks:
            sink.write(block)
    for sink in sinks:
        sink.close(fleet_summary(parts))
    first = parts["columns"][names[0]]
    t, h = rrd_columns(tmp_path / "run.rrd", "/world/target", "Transform3D:translation")
    assert np.array_equal(t, first["t_ns"])
    assert np.allclose([row[0][0] for row in h], 0.05 * first["t_s"])
    assert read_rrd(tmp_path / "run.rrd").entities["/world/target_trail"].rows == len(t)
    frames = [tf.child_frame_id for _, _, m in iter_mcap_messages(tmp_path / "run.mcap", ("/tf",))
              for tf in m.transforms]
    assert frames.count("target") == len(first["t_ns"])
    assert "/scene/target_trail" in read_mcap(tmp_path / "run.mcap").channels


# ------------------------------------------------------------------------------ a killed parent
ORPHAN = """
import os, signal, sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from tests.test_fleet_recording import NAMES, fleet_blocks, fleet_info
from twin.recording import run_folder
out = Path(sys.argv[1])
(recorder,) = run_folder.fleet_sinks(out, True, NAMES, recorder="process")
recorder.open(fleet_info(6.0))
for block in fleet_blocks(6.0)[0]:
    recorder.write(block)
print(recorder.pid, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_parent_leaves_closed_fleet_recordings_ending_in_an_error_event(
        tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    from tests.test_recorder_process import wait_gone
    from twin.paths import REPO_ROOT
    from twin.recording.csv_sink import read_trace_csv
    from twin.recording.readback import read_mcap, read_rrd
    from twin.recording.recorder_wire import ABANDONED

    done = subprocess.run([sys.executable, "-c", ORPHAN, str(tmp_path), str(REPO_ROOT)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == -signal.SIGKILL, done.stderr
    wait_gone(int(done.stdout.split()[0]))
    _, parts = fleet_blocks(6.0)
    rrd, mcap = read_rrd(tmp_path / "run.rrd"), read_mcap(tmp_path / "run.mcap")
    assert not rrd.truncated and not mcap.truncated and rrd.summary is None
    for name in NAMES:
        n = len(parts["columns"][name]["t_ns"])
        assert read_trace_csv(tmp_path / "robots" / name / "trace.csv")["t_ns"].size == n
        assert rrd.entities[f"/world/robots/{name}/pose"].rows == n
        assert mcap.channels[f"/robots/{name}/metrics"].messages == n
    for events in (rrd.events, mcap.events):
        assert events[-1].kind == "error" and ABANDONED in events[-1].message


def test_a_one_robot_folder_with_a_robots_folder_stays_one_robots(tmp_path: Path) -> None:
    from tests.recording_fixtures import drive
    from twin.recording.csv_sink import CsvSink
    from twin.recording.damage_fleet import is_fleet_folder

    _, _, summary = drive([CsvSink(tmp_path / "trace.csv")], 2.0)
    run_folder.write_summary(tmp_path, summary)
    (tmp_path / "robots").mkdir()
    assert not is_fleet_folder(tmp_path)
    (tmp_path / "trace.csv").unlink()
    assert is_fleet_folder(tmp_path)


def test_events_so_far_never_show_a_later_event_of_another_robot(tmp_path: Path) -> None:
    """Robot a's block [1, 1.5) s is sent before robot b's (flush_every_s = 0): b's event at
    1.1 s must still come first in the events-so-far documents."""
    import re

    from twin.recording.readback import rrd_columns
    from twin.recording.rerun_fleet import FleetRerunSink
    from twin.trace.columns import Event

    bs, _ = fleet_blocks(4.0)
    at = {"khepera_a": 1.4, "khepera_b": 1.1}
    out = []
    for b in bs:
        events = ()
        if b.robot in at and b.stop > b.start and b.columns["t_s"][0] <= at[b.robot] <= \
                b.columns["t_s"][-1]:
            events = (Event(round(at[b.robot] * NS_PER_S), "aux_entry", "entered C_a"),)
        out.append(dataclasses.replace(b, events=events) if b.robot != PAIRS else b)
    sink = FleetRerunSink(tmp_path / "run.rrd", flush_every_s=0.0, background=False)
    sink.open(fleet_info(4.0))
    for b in out:
        sink.write(b)
    sink.close(None)
    times, documents = rrd_columns(tmp_path / "run.rrd", "/events_so_far", "TextDocument:text")
    shown = [(int(t), [float(x) for x in re.findall(r"(\d+\.\d+) s ", d[0])])
             for t, d in zip(times, documents, strict=True)]
    assert [len(lines) for _, lines in shown] == [0, 1, 2]
    for t, lines in shown:
        assert lines == sorted(lines) and all(x <= t / NS_PER_S + 1e-9 for x in lines)


# ------------------------------------------------------------------------------ end to end
def test_twin_run_of_a_fleet_writes_a_whole_folder_that_inspect_calls_whole(
        tmp_path: Path, capsys) -> None:
    """The fleet loop (twin.sim.fleet) into fleet_sinks through the recorder process: every
    robot's rows in its trace.csv, run.rrd and run.mcap; a re-run with --overwrite gives the
    same bytes (same scenario and seed)."""
    from twin.cli import main
    from twin.recording.csv_sink import read_trace_csv

    out = tmp_path / "run"
    args = ["run", "scenarios/fleet_two.toml", "--set", "duration_s=2", "--out", str(out),
            "--quiet", "--no-expect"]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    names = tuple(summary["fleet"]["robots"])
    first = {n: (out / "robots" / n / "trace.csv").read_bytes() for n in names}
    for name in names:
        rows = read_trace_csv(out / "robots" / name / "trace.csv")["t_ns"].size
        assert rows == summary["robots"][name]["ticks"] > 0
    capsys.readouterr()
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert all(f"/world/robots/{n}/pose" in text and f"/robots/{n}/metrics" in text
               for n in names)
    assert main([*args, "--overwrite"]) == 0
    assert {n: (out / "robots" / n / "trace.csv").read_bytes() for n in names} == first


def test_a_one_robot_trace_with_law_columns_is_not_damage(tmp_path: Path) -> None:
    """A law's diagnostics (trace columns law_<name>) are part of a whole trace.csv, for one
    robot as for a fleet's; a header with anything else after the columns is still damage."""
    from tests.recording_fixtures import law_run_info, summary_for
    from twin.recording.csv_sink import CsvSink
    from twin.recording.damage import find_damage

    cols = synthetic_columns(2.0)
    cols["law_h"] = cols["eta"] * 2.0
    sink = CsvSink(tmp_path / "trace.csv")
    sink.open(law_run_info(2.0, ("h",)))
    for block in blocks(cols, []):
        sink.write(block)
    sink.close(None)
    run_folder.write_summary(tmp_path, summary_for(cols, len(cols["t_ns"])))
    (tmp_path / "scenario.toml").write_text("")
    assert find_damage(tmp_path) == []
    text = (tmp_path / "trace.csv").read_text()
    (tmp_path / "trace.csv").write_text(text.replace(",law_h\n", ",h\n", 1))
    assert find_damage(tmp_path) == [f"{tmp_path / 'trace.csv'}: the header is not the trace's "
                                     "25 columns and law_ columns"]
