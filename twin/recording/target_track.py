"""Where H is in a recording: the run's ``TargetPath`` from its RunInfo, and H at trace rows.

Every recorder draws the target from ``twin.scenario.target_motion.target_path`` of the run's
resolved scenario (the one path the plant, the QTM stand-in and the summary use), rebuilt here
from ``RunInfo.scenario`` (a plain dict) and the run's seed and duration. Trace blocks that carry
H themselves (columns ``target_x_m``, ``target_y_m``) are drawn from those instead. A still
target (``moving`` False) is drawn exactly as before: static, at ``geometry["target_xy"]``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import SimpleNamespace
from typing import Any

import numpy as np

from twin.scenario.target_motion import MOTION_KEYS, TargetPath, still_path, target_path
from twin.trace.columns import RunInfo

TARGET_COLUMNS = ("target_x_m", "target_y_m")
"""Trace columns holding H [m], where the loop records it (used before the path when present)."""
TARGET_FRAME = "target"
"""The target's frame in run.mcap (``world`` -> ``target``) and its entity in run.rrd."""


def run_target_path(info: RunInfo) -> TargetPath:
    """H(t) of the run described by ``info`` (``target_path`` of its resolved scenario)."""
    hx, hy = (float(v) for v in info.geometry["target_xy"])
    return scenario_target_path(info.scenario, int(info.seed), float(info.duration_s), (hx, hy))


def scenario_target_path(scenario: Mapping[str, Any], seed: int, duration_s: float,
                         still_xy: tuple[float, float]) -> TargetPath:
    """H(t) of a resolved scenario as a plain dict (RunInfo.scenario, scenario.toml), with the
    run's seed and duration [s]; a still target (no ``motion``, or ``"still"``) at
    ``still_xy`` [m]."""
    table = dict(scenario.get("target", {}) or {})
    motion = table.get("motion", "still") or "still"
    if motion == "still":
        return still_path(*still_xy)
    fields: dict[str, Any] = {key: None for keys in MOTION_KEYS.values() for key in keys}
    fields.update(table)
    view = SimpleNamespace(target=SimpleNamespace(**fields), seed=int(seed),
                           duration_s=float(duration_s))
    return target_path(view)


def target_xy_at(columns: Mapping[str, np.ndarray], path: TargetPath) -> np.ndarray:
    """H at each row of a block (n, 2) [m]: the block's ``TARGET_COLUMNS`` when it has them,
    else ``path`` at the rows' times ``t_ns`` [ns]."""
    if all(name in columns for name in TARGET_COLUMNS):
        return np.column_stack([np.asarray(columns[n], dtype=float) for n in TARGET_COLUMNS])
    return path.positions(np.asarray(columns["t_ns"], dtype=np.int64) / 1e9)


def path_samples(path: TargetPath, duration_s: float, step_s: float = 0.1) -> np.ndarray:
    """H every ``step_s`` [s] over [0, duration_s], and at the end (m, 2) [m]."""
    t = np.append(np.arange(0.0, max(duration_s, 0.0), step_s), max(duration_s, 0.0))
    return path.positions(t)


def disc_points(centres: np.ndarray, radius_m: float) -> np.ndarray:
    """Four points on each circle of ``radius_m`` about the (m, 2) ``centres`` (its extreme
    x and y): a cloud whose bounding box holds every circle [m]."""
    offsets = np.array([[radius_m, 0.0], [-radius_m, 0.0], [0.0, radius_m], [0.0, -radius_m]])
    return (centres[:, None, :] + offsets[None, :, :]).reshape(-1, 2)


def framing_info(info: RunInfo, points_xy: np.ndarray) -> RunInfo:
    """``info`` with ``geometry["target_xy"]`` moved to the centre of the bounding box of
    ``points_xy`` (m, 2) [m]: the top view centred on all a moving-target run shows."""
    lo, hi = points_xy.min(axis=0), points_xy.max(axis=0)
    centre = [float(v) for v in 0.5 * (lo + hi)]
    return dataclasses.replace(info, geometry={**dict(info.geometry), "target_xy": centre})


def relative_info(info: RunInfo) -> RunInfo:
    """``info`` in H's frame: target at the origin, the robot's start relative to H(0); the
    circle labels of a moving target are placed in it (they move with the circles)."""
    hx, hy = (float(v) for v in info.geometry["target_xy"])
    scenario = dict(info.scenario)
    robot = dict(scenario.get("robot", {}) or {})
    if "x_m" in robot and "y_m" in robot:
        robot["x_m"], robot["y_m"] = float(robot["x_m"]) - hx, float(robot["y_m"]) - hy
    scenario["robot"] = robot
    return dataclasses.replace(info, scenario=scenario,
                               geometry={**dict(info.geometry), "target_xy": [0.0, 0.0]})


def label_window(view: tuple[float, float, float, float],
                 h_xy: np.ndarray) -> tuple[float, float, float, float] | None:
    """Where a label fixed in H's frame stays inside the ``view`` (x0, y0, x1, y1) [m] for every
    H of ``h_xy`` (m, 2) [m]: the view shifted by H's least and greatest position (offsets
    from H [m]); None when H travels further than the view is wide or high."""
    x0, y0, x1, y1 = view
    lo, hi = h_xy.min(axis=0), h_xy.max(axis=0)
    window = (x0 - lo[0], y0 - lo[1], x1 - hi[0], y1 - hi[1])
    return window if window[0] < window[2] and window[1] < window[3] else None


def moving_framing(info: RunInfo, path: TargetPath,
                   trail: np.ndarray | None) -> tuple[RunInfo, np.ndarray]:
    """A moving target's top view: ``info`` centred on (``framing_info``), and the points [m]
    framing, H's path with its desired circle, the robot's start and the robot's path
    ``trail`` (m, 2) when known."""
    seen = [disc_points(path_samples(path, info.duration_s), float(info.geometry["desired_m"]))]
    robot = info.scenario.get("robot", {}) or {}
    if "x_m" in robot and "y_m" in robot:
        seen.append(np.array([[float(robot["x_m"]), float(robot["y_m"])]]))
    if trail is not None and len(trail):
        seen.append(np.asarray(trail, dtype=float)[:, :2])
    points = np.concatenate(seen)
    return framing_info(info, points), points
