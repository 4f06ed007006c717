"""What the figures of ``plots`` draw besides the trace, and the helpers they share.

``RunGeometry`` (target, radii, delta, speed, direction) comes from the run's scenario.toml;
``load_run`` reads a run folder's trace.csv, scenario.toml and summary.json.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from twin.errors import RecordingError
from twin.recording import AUXILIARY_RGB, RGB

DPI = 150


def rgb01(rgb: RGB) -> tuple[float, float, float]:
    return (rgb[0] / 255, rgb[1] / 255, rgb[2] / 255)


@dataclass(frozen=True)
class RunGeometry:
    """What the figures draw besides the trace: target [m], radii [m], delta [-], speed [m/s],
    wheel limit [m/s], direction ("cw" or "ccw"), and the run's name and kappa for titles."""

    target_xy: tuple[float, float]
    desired_m: float
    auxiliary_m: float
    safety_m: float
    delta: float
    speed_mps: float
    wheel_limit_mps: float
    direction: str
    name: str
    kappa: float
    target_path: Any = None
    """H(t) (``TargetPath``) when the target moves, else None (H fixed at ``target_xy``)."""

    @property
    def goal_bearing_rad(self) -> float:
        return math.pi / 2 if self.direction == "cw" else 3 * math.pi / 2

    @property
    def steady_turn_rate_radps(self) -> float:
        """Omega on C_d: -V/r_d clockwise, +V/r_d anticlockwise [rad/s]."""
        sign = -1.0 if self.direction == "cw" else 1.0
        return sign * self.speed_mps / self.desired_m

    @classmethod
    def from_scenario(cls, scenario: Mapping[str, Any]) -> RunGeometry:
        from twin.recording.target_track import scenario_target_path
        from twin.robot.hardware import MAX_WHEEL_SPEED_MPS

        target, circles = scenario.get("target", {}), scenario["circles"]
        controller, robot = scenario.get("controller", {}), scenario.get("robot", {})
        target_xy = (float(target.get("x_m", 0.0)), float(target.get("y_m", 0.0)))
        path = scenario_target_path(scenario, int(scenario.get("seed", 0)),
                                    float(scenario.get("duration_s", 0.0)), target_xy)
        return cls(
            target_xy=target_xy, target_path=path if path.moving else None,
            desired_m=float(circles["desired_m"]),
            auxiliary_m=float(circles["auxiliary_m"]),
            safety_m=float(circles["safety_m"]),
            delta=float(controller.get("delta", math.nan)),
            speed_mps=float(robot.get("speed_mps", math.nan)),
            wheel_limit_mps=MAX_WHEEL_SPEED_MPS,
            direction=str(controller.get("direction", "cw")),
            name=str(scenario.get("name", "run")),
            kappa=float(controller.get("kappa", math.nan)),
        )


# ----------------------------------------------------------------------------- loading
def load_run(run_dir: Path) -> tuple[dict[str, np.ndarray], RunGeometry, Mapping[str, Any]]:
    """(trace columns, geometry, summary or {}) of a run folder."""
    from twin.recording.csv_sink import read_trace_csv

    trace_path, scenario_path = run_dir / "trace.csv", run_dir / "scenario.toml"
    for path in (trace_path, scenario_path):
        if not path.exists():
            raise RecordingError(f"{path}: missing; plots need trace.csv and scenario.toml")
    columns = read_trace_csv(trace_path)
    if columns["t_s"].size < 2:
        raise RecordingError(f"{trace_path}: {columns['t_s'].size} rows; nothing to plot")
    try:
        scenario = tomllib.loads(scenario_path.read_text(encoding="utf-8"))
        geometry = RunGeometry.from_scenario(scenario)
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as error:
        raise RecordingError(f"{scenario_path}: cannot take the circles from it: {error}") from None
    summary_path = run_dir / "summary.json"
    summary: Mapping[str, Any] = {}
    if summary_path.exists():
        try:
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
        except ValueError:
            summary = {}
    return columns, geometry, summary


# ----------------------------------------------------------------------------- helpers
def pi_formatter(value: float, _pos: int) -> str:
    """Tick labels in multiples of pi/4: 0, π/4, π/2, 3π/4, π, ..."""
    quarters = round(value / (math.pi / 4))
    if abs(value - quarters * math.pi / 4) > 1e-6:
        return f"{value:.2f}"
    if quarters == 0:
        return "0"
    num, den = (quarters, 4)
    g = math.gcd(num, den)
    num, den = num // g, den // g
    top = "π" if num == 1 else ("−π" if num == -1 else f"{num}π")
    return top if den == 1 else f"{top}/{den}"


def hline(ax: Axes, y: float, label: str, rgb: RGB, style: str = "--") -> None:
    if math.isfinite(y):
        ax.axhline(y, color=rgb01(rgb), linestyle=style, linewidth=1.0, label=label)


def aux_entries(columns: Mapping[str, np.ndarray], r_a: float) -> np.ndarray:
    """Row indices where the true range crosses r_a inwards."""
    inside = columns["range_m"] < r_a
    return np.flatnonzero(inside[1:] & ~inside[:-1]) + 1


def shade_inside(ax: Axes, t: np.ndarray, inside: np.ndarray) -> None:
    """Light bands over the stretches inside C_a."""
    edges = np.flatnonzero(np.diff(inside.astype(np.int8))) + 1
    bounds = np.concatenate(([0], edges, [len(t)]))
    for a, b in itertools.pairwise(bounds.tolist()):
        if inside[a]:
            ax.axvspan(t[a], t[min(b, len(t) - 1)], color=rgb01(AUXILIARY_RGB), alpha=0.25, lw=0)


def figure_title(geometry: RunGeometry, summary: Mapping[str, Any]) -> str:
    parts = [geometry.name]
    if math.isfinite(geometry.kappa):
        parts.append(f"κ = {geometry.kappa:g}")
    if math.isfinite(geometry.delta):
        parts.append(f"δ = {geometry.delta:g}")
    status = summary.get("status")
    if status and status != "ok":
        parts.append(f"status: {status}")
    return ",  ".join(parts)


def save_figure(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    return path
