"""PNG figures of a fleet's run (docs/fleet.md), from its folder's files: each robot's
``robots/<name>/trace.csv``, fleet.csv, scenario.toml and summary.json.

- ``fleet_trajectory.png``: every robot's path in its colour (start circle, end square) with H
  (or H's path, the circles about where it ends) and the circles C_d, C_a, C_s, equal axes;
- ``fleet_range_distance.png``: r(t) of every robot with r_d, r_a, r_s, and the least centre
  distance between two robots against time with the contact distance.

Robot i's colour is ``rerun_fleet_layout.robot_colour(i)``, as in run.rrd.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
from matplotlib.figure import Figure

from twin.errors import RecordingError
from twin.recording import AUXILIARY_RGB, DESIRED_RGB, SAFETY_RGB, TARGET_RGB, robot_colour
from twin.recording.damage_fleet import fleet_names
from twin.recording.fleet_csv import FLEET_CSV, read_fleet_csv, robot_trace_name
from twin.recording.plots_geometry import RunGeometry, figure_title, hline, rgb01, save_figure

FLEET_FIGURE_NAMES = ("fleet_trajectory.png", "fleet_range_distance.png")
Columns = Mapping[str, np.ndarray]


def load_fleet(run_dir: Path) -> tuple[dict[str, Columns], Columns, RunGeometry, dict[str, Any]]:
    """(each robot's trace columns, fleet.csv's columns, geometry, summary or {})."""
    from twin.recording.csv_sink import read_trace_csv

    scenario_path = run_dir / "scenario.toml"
    names = fleet_names(run_dir)
    paths = [run_dir / robot_trace_name(n) for n in names] + [run_dir / FLEET_CSV, scenario_path]
    for path in paths:
        if not path.exists():
            raise RecordingError(f"{path}: missing; a fleet's plots need every robot's trace.csv,"
                                 " fleet.csv and scenario.toml")
    robots = {n: read_trace_csv(run_dir / robot_trace_name(n)) for n in names}
    for name, columns in robots.items():
        if columns["t_s"].size < 2:
            raise RecordingError(f"{run_dir / robot_trace_name(name)}: "
                                 f"{columns['t_s'].size} rows; nothing to plot")
    try:
        geometry = RunGeometry.from_scenario(tomllib.loads(scenario_path.read_text("utf-8")))
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as error:
        raise RecordingError(f"{scenario_path}: cannot take the circles from it: {error}") from None
    try:
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        summary = {}
    return robots, read_fleet_csv(run_dir / FLEET_CSV), geometry, summary


def plot_fleet_trajectory(robots: Mapping[str, Columns], g: RunGeometry,
                          summary: Mapping[str, Any], path: Path | None = None) -> Any:
    """Every robot's path with H and the three circles on equal axes."""
    fig = Figure(figsize=(8.6, 5.6), layout="constrained")
    ax = fig.add_subplot()
    first = next(iter(robots.values()))
    h_path = None if g.target_path is None else g.target_path.positions(first["t_s"])
    hx, hy = g.target_xy if h_path is None else (float(v) for v in h_path[-1])
    angle = np.linspace(0, 2 * math.pi, 361)
    for radius, label, rgb, style in ((g.desired_m, "C_d", DESIRED_RGB, "--"),
                                      (g.auxiliary_m, "C_a", AUXILIARY_RGB, "-."),
                                      (g.safety_m, "C_s", SAFETY_RGB, "-")):
        ax.plot(hx + radius * np.cos(angle), hy + radius * np.sin(angle), style,
                color=rgb01(rgb), lw=1.4, label=f"${label[0]}_{label[2]}$ = {radius:g} m")
    xs, ys = [np.array([hx - g.desired_m, hx + g.desired_m])], [np.array([hy - g.desired_m,
                                                                            hy + g.desired_m])]
    for i, (name, c) in enumerate(robots.items()):
        color = rgb01(robot_colour(i)[1])
        x, y = c["x_m"], c["y_m"]
        ax.plot(x, y, color=color, lw=0.9, label=f"{name} (min r {np.nanmin(c['range_m']):.3f} m)")
        ax.plot(x[0], y[0], "o", ms=7, mfc="white", mec=color, mew=1.5)
        ax.plot(x[-1], y[-1], "s", ms=6, color=color)
        xs.append(x)
        ys.append(y)
    if h_path is None:
        ax.plot(hx, hy, marker="*", ms=13, color=rgb01(TARGET_RGB), ls="none", label="target H")
    else:
        ax.plot(h_path[:, 0], h_path[:, 1], "--", color=rgb01(TARGET_RGB), lw=1.1,
                label="target path H(t)")
        ax.plot(hx, hy, marker="*", ms=13, color=rgb01(TARGET_RGB), ls="none", label="H at end")
        xs.append(h_path[:, 0])
        ys.append(h_path[:, 1])
    x_all, y_all = np.concatenate(xs), np.concatenate(ys)
    pad = 0.08 * max(float(np.ptp(x_all)), float(np.ptp(y_all)), 1e-3)
    ax.set_xlim(float(x_all.min()) - pad, float(x_all.max()) + pad)
    ax.set_ylim(float(y_all.min()) - pad, float(y_all.max()) + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.set_title(figure_title(g, summary) + "  (start ○, end □)", fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    return fig if path is None else save_figure(fig, path)


def contact_distance(summary: Mapping[str, Any]) -> float:
    """The summary's ``fleet.contact_distance_m`` [m], NaN when absent."""
    fleet = summary.get("fleet") if isinstance(summary.get("fleet"), Mapping) else {}
    value = fleet.get("contact_distance_m")
    return float(value) if isinstance(value, (int, float)) else math.nan


def plot_fleet_range_distance(robots: Mapping[str, Columns], pairs: Columns, g: RunGeometry,
                              summary: Mapping[str, Any], path: Path | None = None) -> Any:
    """r(t) of every robot with r_d, r_a, r_s; the least robot distance with the contact
    distance."""
    fig = Figure(figsize=(9.0, 6.4), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    for i, (name, c) in enumerate(robots.items()):
        top.plot(c["t_s"], c["range_m"], color=rgb01(robot_colour(i)[1]), lw=1.0, label=name)
    hline(top, g.desired_m, f"$r_d$ = {g.desired_m:g} m", DESIRED_RGB)
    hline(top, g.auxiliary_m, f"$r_a$ = {g.auxiliary_m:g} m", AUXILIARY_RGB, "-.")
    hline(top, g.safety_m, f"$r_s$ = {g.safety_m:g} m", SAFETY_RGB, "-")
    top.set_ylabel("range r [m]")
    top.set_title(figure_title(g, summary), fontsize=10)
    t = pairs["t_ns"] / 1e9
    distance = pairs["min_distance_m"]
    bottom.plot(t, distance, color="black", lw=1.0, label="least robot centre distance")
    contact = contact_distance(summary)
    hline(bottom, contact, f"contact {contact:g} m", SAFETY_RGB, "-")
    if distance.size and np.isfinite(distance).any():
        k = int(np.nanargmin(distance))
        bottom.plot(t[k], distance[k], "x", ms=8, color=rgb01(SAFETY_RGB),
                    label=f"closest {distance[k]:.3f} m at {t[k]:.2f} s")
    bottom.set_ylabel("distance [m]")
    bottom.set_xlabel("t [s]")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return fig if path is None else save_figure(fig, path)


def plot_fleet_run(run_dir: str | Path) -> list[Path]:
    """Write the fleet's figures into its folder; returns their paths (``FLEET_FIGURE_NAMES``)."""
    run_dir = Path(run_dir)
    robots, pairs, geometry, summary = load_fleet(run_dir)
    trajectory, ranges = (run_dir / name for name in FLEET_FIGURE_NAMES)
    return [plot_fleet_trajectory(robots, geometry, summary, trajectory),
            plot_fleet_range_distance(robots, pairs, geometry, summary, ranges)]
