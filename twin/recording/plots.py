"""PNG figures of a run in the paper's style, from the files of its run folder.

``plot_run(run_dir)`` reads trace.csv, scenario.toml and (if present) summary.json and writes

- ``trajectory.png``: the path in the plane with H and the circles C_d, C_a, C_s (equal axes),
  start, end, entries into C_a and the closest approach;
- ``range_bearing_control.png``: r(t) with r_d, r_a, r_s; theta(t) with its goal; Omega(t) with
  the steady-state value -V/r_d (clockwise) -- the paper's three panels;
- ``diagnostics.png``: wheel commands and rim speeds against the limit, eta and delta, the
  barrier margin delta^2 - eta^2, the range-rate estimate against the true range rate.

Matplotlib's Agg canvas is used directly (no pyplot, no global state).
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
from matplotlib.ticker import FuncFormatter, MultipleLocator

from twin.errors import RecordingError
from twin.recording import (
    AUXILIARY_RGB,
    DESIRED_RGB,
    MEASURED_RGB,
    REFERENCE_RGB,
    RGB,
    ROBOT_RGB,
    SAFETY_RGB,
    TARGET_RGB,
)

FIGURE_NAMES = ("trajectory.png", "range_bearing_control.png", "diagnostics.png")
DPI = 150


def _c(rgb: RGB) -> tuple[float, float, float]:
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
        from twin.robot.hardware import MAX_WHEEL_SPEED_MPS

        target, circles = scenario.get("target", {}), scenario["circles"]
        controller, robot = scenario.get("controller", {}), scenario.get("robot", {})
        return cls(
            target_xy=(float(target.get("x_m", 0.0)), float(target.get("y_m", 0.0))),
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
def _pi_formatter(value: float, _pos: int) -> str:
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


def _hline(ax: Axes, y: float, label: str, rgb: RGB, style: str = "--") -> None:
    if math.isfinite(y):
        ax.axhline(y, color=_c(rgb), linestyle=style, linewidth=1.0, label=label)


def _entries(columns: Mapping[str, np.ndarray], r_a: float) -> np.ndarray:
    """Row indices where the true range crosses r_a inwards."""
    inside = columns["range_m"] < r_a
    return np.flatnonzero(inside[1:] & ~inside[:-1]) + 1


def _shade_inside(ax: Axes, t: np.ndarray, inside: np.ndarray) -> None:
    """Light bands over the stretches inside C_a."""
    edges = np.flatnonzero(np.diff(inside.astype(np.int8))) + 1
    bounds = np.concatenate(([0], edges, [len(t)]))
    for a, b in itertools.pairwise(bounds.tolist()):
        if inside[a]:
            ax.axvspan(t[a], t[min(b, len(t) - 1)], color=_c(AUXILIARY_RGB), alpha=0.25, lw=0)


def _title(geometry: RunGeometry, summary: Mapping[str, Any]) -> str:
    parts = [geometry.name]
    if math.isfinite(geometry.kappa):
        parts.append(f"κ = {geometry.kappa:g}")
    if math.isfinite(geometry.delta):
        parts.append(f"δ = {geometry.delta:g}")
    status = summary.get("status")
    if status and status != "ok":
        parts.append(f"status: {status}")
    return ",  ".join(parts)


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    return path


# ----------------------------------------------------------------------------- figures
def plot_trajectory(columns: Mapping[str, np.ndarray], g: RunGeometry,
                    summary: Mapping[str, Any], path: Path) -> Path:
    """The path in the plane with the three circles, labelled, on equal axes."""
    fig = Figure(figsize=(8.6, 5.6), layout="constrained")
    ax = fig.add_subplot()
    hx, hy = g.target_xy
    angle = np.linspace(0, 2 * math.pi, 361)
    circles = ((g.desired_m, "C_d", "r_d", DESIRED_RGB, "--"),
               (g.auxiliary_m, "C_a", "r_a", AUXILIARY_RGB, "-."),
               (g.safety_m, "C_s", "r_s", SAFETY_RGB, "-"))
    ax.fill(hx + g.safety_m * np.cos(angle), hy + g.safety_m * np.sin(angle),
            color=_c(SAFETY_RGB), alpha=0.08, lw=0)
    for (radius, name, symbol, rgb, style), at in zip(circles, (100, 125, 150), strict=True):
        ax.plot(hx + radius * np.cos(angle), hy + radius * np.sin(angle), style, zorder=3,
                color=_c(rgb), lw=1.6, label=f"${name[0]}_{name[2]}$: ${symbol}$ = {radius:g} m")
        a = math.radians(at)
        where = (hx + radius * math.cos(a), hy + radius * math.sin(a))
        ax.annotate(f"${name[0]}_{name[2]}$", where,
                    xytext=(-3, 3), textcoords="offset points", ha="right", va="bottom",
                    color=_c(rgb), fontsize=11, zorder=5,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85})
    x, y = columns["x_m"], columns["y_m"]
    ax.plot(x, y, color=_c(ROBOT_RGB), lw=0.9, alpha=0.9, label="robot path")
    ax.plot(hx, hy, marker="*", ms=13, color=_c(TARGET_RGB), ls="none", label="target H")
    ax.annotate("H", (hx, hy), xytext=(6, -12), textcoords="offset points", fontsize=11)
    ax.plot(x[0], y[0], "o", ms=7, mfc="white", mec=_c(ROBOT_RGB), mew=1.5, label="start")
    _heading_arrow(ax, x[0], y[0], float(columns["heading_rad"][0]), g.desired_m)
    ax.plot(x[-1], y[-1], "s", ms=6, color=_c(ROBOT_RGB), label="end")
    entries = _entries(columns, g.auxiliary_m)
    if entries.size:
        ax.plot(x[entries], y[entries], "v", ms=6, color=_c(AUXILIARY_RGB),
                label=f"entries into $C_a$ ({entries.size})")
    closest = int(np.argmin(columns["range_m"]))
    ax.plot([hx, x[closest]], [hy, y[closest]], ":", color=_c(SAFETY_RGB), lw=1.0)
    ax.plot(x[closest], y[closest], "x", ms=7, color=_c(SAFETY_RGB),
            label=f"closest approach {columns['range_m'][closest]:.3f} m")
    reach = max(g.desired_m, float(np.max(np.hypot(x - hx, y - hy))))
    pad = 0.08 * reach
    ax.set_xlim(min(hx - g.desired_m, float(x.min())) - pad,
                max(hx + g.desired_m, float(x.max())) + pad)
    ax.set_ylim(min(hy - g.desired_m, float(y.min())) - pad,
                max(hy + g.desired_m, float(y.max())) + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.set_title(_title(g, summary), fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    return _save(fig, path)


def _heading_arrow(ax: Axes, x: float, y: float, heading: float, scale: float) -> None:
    length = 0.22 * scale
    ax.annotate("", xy=(x + length * math.cos(heading), y + length * math.sin(heading)),
                xytext=(x, y), zorder=6,
                arrowprops={"arrowstyle": "-|>", "color": _c(ROBOT_RGB), "lw": 1.8})


def plot_range_bearing_control(columns: Mapping[str, np.ndarray], g: RunGeometry,
                               summary: Mapping[str, Any], path: Path) -> Path:
    """The paper's three panels against time: (a) range, (b) bearing, (c) control."""
    fig = Figure(figsize=(13.0, 4.0), layout="constrained")
    axes = fig.subplots(1, 3, sharex=True)
    t = columns["t_s"]
    inside = columns["range_m"] < g.auxiliary_m
    ax = axes[0]
    ax.plot(t, columns["range_m"], color=_c(ROBOT_RGB), lw=1.2, label="r (true)")
    _hline(ax, g.desired_m, f"$r_d$ = {g.desired_m:g} m", DESIRED_RGB)
    _hline(ax, g.auxiliary_m, f"$r_a$ = {g.auxiliary_m:g} m", AUXILIARY_RGB, "-.")
    _hline(ax, g.safety_m, f"$r_s$ = {g.safety_m:g} m", SAFETY_RGB, "-")
    ax.set_ylabel("range r [m]")
    ax.set_ylim(bottom=0.0)
    ax.set_title("(a) Range", fontsize=10)
    ax = axes[1]
    ax.plot(t, columns["bearing_rad"], color=_c(ROBOT_RGB), lw=1.2, label="θ (true)")
    _hline(ax, g.goal_bearing_rad, "goal θ", REFERENCE_RGB)
    ax.yaxis.set_major_locator(MultipleLocator(math.pi / 4))
    ax.yaxis.set_major_formatter(FuncFormatter(_pi_formatter))
    low = 0.0 if g.direction == "cw" else math.pi
    ax.set_ylim(low, low + math.pi)
    ax.set_ylabel("bearing θ [rad]")
    ax.set_title("(b) Bearing", fontsize=10)
    ax = axes[2]
    ax.plot(t, columns["turn_rate_cmd_radps"], color=_c(ROBOT_RGB), lw=1.0, label="Ω (command)")
    sign = "−" if g.direction == "cw" else "+"
    _hline(ax, g.steady_turn_rate_radps,
           f"{sign}V/$r_d$ = {g.steady_turn_rate_radps:.3g} rad/s", REFERENCE_RGB)
    ax.set_ylabel("turn rate Ω [rad/s]")
    ax.set_title("(c) Control", fontsize=10)
    for ax in axes:
        _shade_inside(ax, t, inside)
        ax.set_xlabel("time t [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        ax.set_xlim(t[0], t[-1])
    fig.suptitle(_title(g, summary) + "   (shaded: inside $C_a$)", fontsize=10)
    return _save(fig, path)


def plot_diagnostics(columns: Mapping[str, np.ndarray], g: RunGeometry,
                     summary: Mapping[str, Any], path: Path) -> Path:
    """Wheels against the limit, eta against delta, the barrier margin, the range-rate."""
    fig = Figure(figsize=(12.0, 7.0), layout="constrained")
    (wheels, eta), (margin, rdot) = fig.subplots(2, 2, sharex=True)
    t = columns["t_s"]
    barrier_eta = np.where(columns["inside_aux"], np.nan, columns["eta"])  # defined for r >= r_a
    wheels.plot(t, columns["wheel_left_cmd_mps"], lw=0.8, color=_c(ROBOT_RGB), label="left command")
    wheels.plot(t, columns["wheel_right_cmd_mps"], lw=0.8, color=(1.0, 0.5, 0.05),
                label="right command")
    wheels.plot(t, columns["wheel_left_mps"], lw=0.8, ls=":", color=(0.09, 0.75, 0.81),
                label="left rim")
    wheels.plot(t, columns["wheel_right_mps"], lw=0.8, ls=":", color=_c(SAFETY_RGB),
                label="right rim")
    _hline(wheels, g.wheel_limit_mps, f"±limit {g.wheel_limit_mps:.4g} m/s", REFERENCE_RGB)
    _hline(wheels, -g.wheel_limit_mps, "", REFERENCE_RGB)
    speeds = np.concatenate([columns[k] for k in ("wheel_left_cmd_mps", "wheel_right_cmd_mps",
                                                    "wheel_left_mps", "wheel_right_mps")])
    low = min(0.0, float(np.nanmin(speeds)))
    wheels.set_ylim(low - 0.05, max(g.wheel_limit_mps, float(np.nanmax(speeds))) + 0.05)
    wheels.set_ylabel("wheel speed [m/s]")
    wheels.set_title("Wheel commands and rim speeds", fontsize=10)
    eta.plot(t, barrier_eta, lw=1.0, color=_c(ROBOT_RGB), label="η (controller)")
    if np.isfinite(columns["eta_true"]).any() and np.any(columns["eta_true"] != 0):
        eta.plot(t, columns["eta_true"], lw=0.8, ls=":", color=_c(MEASURED_RGB), label="η (true)")
    _hline(eta, g.delta, f"δ = {g.delta:g}", SAFETY_RGB)
    eta.set_ylabel("η [-]")
    eta.set_title("Equilibrium function η against the barrier δ", fontsize=10)
    margin.plot(t, g.delta**2 - barrier_eta**2, lw=1.0, color=_c(ROBOT_RGB),
                label="δ² − η²")
    _hline(margin, 0.0, "barrier", SAFETY_RGB, "-")
    margin.set_ylabel("δ² − η² [-]")
    margin.set_title("Barrier margin (must stay > 0)", fontsize=10)
    true_rate = np.gradient(columns["range_m"], t)
    rdot.plot(t, columns["range_rate_est_mps"], lw=0.8, color=_c(ROBOT_RGB), label="estimate")
    rdot.plot(t, true_rate, lw=0.8, ls=":", color=_c(TARGET_RGB), label="true (from r(t))")
    rdot.set_ylabel("range rate [m/s]")
    rdot.set_title("Range-rate estimate", fontsize=10)
    inside = columns["range_m"] < g.auxiliary_m
    for ax in (wheels, eta, margin, rdot):
        _shade_inside(ax, t, inside)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        ax.set_xlim(t[0], t[-1])
    margin.set_xlabel("time t [s]")
    rdot.set_xlabel("time t [s]")
    fig.suptitle(_title(g, summary) + "   (shaded: inside $C_a$)", fontsize=10)
    return _save(fig, path)


def plot_run(run_dir: str | Path) -> list[Path]:
    """Write the run's PNG figures into its folder; returns their paths (``FIGURE_NAMES``)."""
    run_dir = Path(run_dir)
    columns, geometry, summary = load_run(run_dir)
    trajectory, panels, diagnostics = (run_dir / name for name in FIGURE_NAMES)
    return [
        plot_trajectory(columns, geometry, summary, trajectory),
        plot_range_bearing_control(columns, geometry, summary, panels),
        plot_diagnostics(columns, geometry, summary, diagnostics),
    ]
