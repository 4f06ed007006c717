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

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, MultipleLocator

from twin.recording import (
    AUXILIARY_RGB,
    DESIRED_RGB,
    MEASURED_RGB,
    REFERENCE_RGB,
    ROBOT_RGB,
    SAFETY_RGB,
    TARGET_RGB,
)
from twin.recording.plots_geometry import (
    DPI,
    RunGeometry,
    aux_entries,
    figure_title,
    hline,
    load_run,
    pi_formatter,
    rgb01,
    save_figure,
    shade_inside,
)

FIGURE_NAMES = ("trajectory.png", "range_bearing_control.png", "diagnostics.png")

_pi_formatter = pi_formatter  # the name tests/test_plots.py knows

__all__ = ["DPI", "FIGURE_NAMES", "RunGeometry", "_pi_formatter", "load_run", "plot_run",
           "run_figures"]


# ----------------------------------------------------------------------------- figures
def plot_trajectory(columns: Mapping[str, np.ndarray], g: RunGeometry,
                    summary: Mapping[str, Any], path: Path | None = None) -> Any:
    """The path in the plane with the three circles, labelled, on equal axes."""
    fig = Figure(figsize=(8.6, 5.6), layout="constrained")
    ax = fig.add_subplot()
    hx, hy = g.target_xy
    h_path = None if g.target_path is None else g.target_path.positions(columns["t_s"])
    if h_path is not None:  # a moving H: its path, the circles about where it ends
        hx, hy = (float(v) for v in h_path[-1])
    angle = np.linspace(0, 2 * math.pi, 361)
    circles = ((g.desired_m, "C_d", "r_d", DESIRED_RGB, "--"),
               (g.auxiliary_m, "C_a", "r_a", AUXILIARY_RGB, "-."),
               (g.safety_m, "C_s", "r_s", SAFETY_RGB, "-"))
    ax.fill(hx + g.safety_m * np.cos(angle), hy + g.safety_m * np.sin(angle),
            color=rgb01(SAFETY_RGB), alpha=0.08, lw=0)
    for (radius, name, symbol, rgb, style), at in zip(circles, (100, 125, 150), strict=True):
        ax.plot(hx + radius * np.cos(angle), hy + radius * np.sin(angle), style, zorder=3,
                color=rgb01(rgb), lw=1.6, label=f"${name[0]}_{name[2]}$: ${symbol}$ = {radius:g} m")
        a = math.radians(at)
        where = (hx + radius * math.cos(a), hy + radius * math.sin(a))
        ax.annotate(f"${name[0]}_{name[2]}$", where,
                    xytext=(-3, 3), textcoords="offset points", ha="right", va="bottom",
                    color=rgb01(rgb), fontsize=11, zorder=5,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85})
    x, y = columns["x_m"], columns["y_m"]
    ax.plot(x, y, color=rgb01(ROBOT_RGB), lw=0.9, alpha=0.9, label="robot path")
    if h_path is None:
        ax.plot(hx, hy, marker="*", ms=13, color=rgb01(TARGET_RGB), ls="none", label="target H")
        ax.annotate("H", (hx, hy), xytext=(6, -12), textcoords="offset points", fontsize=11)
    else:
        _target_path(ax, h_path)
    ax.plot(x[0], y[0], "o", ms=7, mfc="white", mec=rgb01(ROBOT_RGB), mew=1.5, label="start")
    _heading_arrow(ax, x[0], y[0], float(columns["heading_rad"][0]), g.desired_m)
    ax.plot(x[-1], y[-1], "s", ms=6, color=rgb01(ROBOT_RGB), label="end")
    entries = aux_entries(columns, g.auxiliary_m)
    if entries.size:
        ax.plot(x[entries], y[entries], "v", ms=6, color=rgb01(AUXILIARY_RGB),
                label=f"entries into $C_a$ ({entries.size})")
    closest = int(np.argmin(columns["range_m"]))
    cx, cy = (hx, hy) if h_path is None else (float(v) for v in h_path[closest])
    ax.plot([cx, x[closest]], [cy, y[closest]], ":", color=rgb01(SAFETY_RGB), lw=1.0)
    ax.plot(x[closest], y[closest], "x", ms=7, color=rgb01(SAFETY_RGB),
            label=f"closest approach {columns['range_m'][closest]:.3f} m")
    reach = max(g.desired_m, float(np.max(np.hypot(x - hx, y - hy))))
    pad = 0.08 * reach
    if h_path is not None:  # the whole of H's path in view too
        x, y = np.concatenate([x, h_path[:, 0]]), np.concatenate([y, h_path[:, 1]])
    ax.set_xlim(min(hx - g.desired_m, float(x.min())) - pad,
                max(hx + g.desired_m, float(x.max())) + pad)
    ax.set_ylim(min(hy - g.desired_m, float(y.min())) - pad,
                max(hy + g.desired_m, float(y.max())) + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.set_title(figure_title(g, summary), fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    return fig if path is None else save_figure(fig, path)


def _target_path(ax: Axes, h_path: np.ndarray) -> None:
    """A moving H: its path (n, 2) [m] at the trace's rows, hollow at the start, filled at
    the end (where the circles are drawn)."""
    color = rgb01(TARGET_RGB)
    ax.plot(h_path[:, 0], h_path[:, 1], "--", color=color, lw=1.1, label="target path H(t)")
    ax.plot(*h_path[0], marker="*", ms=13, mfc="white", mec=color, ls="none", label="H at start")
    ax.plot(*h_path[-1], marker="*", ms=13, color=color, ls="none", label="H at end")
    ax.annotate("H", tuple(h_path[-1]), xytext=(6, -12), textcoords="offset points",
                fontsize=11)


def _heading_arrow(ax: Axes, x: float, y: float, heading: float, scale: float) -> None:
    length = 0.22 * scale
    ax.annotate("", xy=(x + length * math.cos(heading), y + length * math.sin(heading)),
                xytext=(x, y), zorder=6,
                arrowprops={"arrowstyle": "-|>", "color": rgb01(ROBOT_RGB), "lw": 1.8})


def plot_range_bearing_control(columns: Mapping[str, np.ndarray], g: RunGeometry,
                               summary: Mapping[str, Any], path: Path | None = None) -> Any:
    """The paper's three panels against time: (a) range, (b) bearing, (c) control."""
    fig = Figure(figsize=(13.0, 4.0), layout="constrained")
    axes = fig.subplots(1, 3, sharex=True)
    t = columns["t_s"]
    inside = columns["range_m"] < g.auxiliary_m
    ax = axes[0]
    ax.plot(t, columns["range_m"], color=rgb01(ROBOT_RGB), lw=1.2, label="r (true)")
    hline(ax, g.desired_m, f"$r_d$ = {g.desired_m:g} m", DESIRED_RGB)
    hline(ax, g.auxiliary_m, f"$r_a$ = {g.auxiliary_m:g} m", AUXILIARY_RGB, "-.")
    hline(ax, g.safety_m, f"$r_s$ = {g.safety_m:g} m", SAFETY_RGB, "-")
    ax.set_ylabel("range r [m]")
    ax.set_ylim(bottom=0.0)
    ax.set_title("(a) Range", fontsize=10)
    ax = axes[1]
    ax.plot(t, columns["bearing_rad"], color=rgb01(ROBOT_RGB), lw=1.2, label="θ (true)")
    hline(ax, g.goal_bearing_rad, "goal θ", REFERENCE_RGB)
    ax.yaxis.set_major_locator(MultipleLocator(math.pi / 4))
    ax.yaxis.set_major_formatter(FuncFormatter(pi_formatter))
    low = 0.0 if g.direction == "cw" else math.pi
    ax.set_ylim(low, low + math.pi)
    ax.set_ylabel("bearing θ [rad]")
    ax.set_title("(b) Bearing", fontsize=10)
    ax = axes[2]
    ax.plot(t, columns["turn_rate_cmd_radps"], color=rgb01(ROBOT_RGB), lw=1.0, label="Ω (command)")
    sign = "−" if g.direction == "cw" else "+"
    hline(ax, g.steady_turn_rate_radps,
           f"{sign}V/$r_d$ = {g.steady_turn_rate_radps:.3g} rad/s", REFERENCE_RGB)
    ax.set_ylabel("turn rate Ω [rad/s]")
    ax.set_title("(c) Control", fontsize=10)
    for ax in axes:
        shade_inside(ax, t, inside)
        ax.set_xlabel("time t [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        ax.set_xlim(t[0], t[-1])
    fig.suptitle(figure_title(g, summary) + "   (shaded: inside $C_a$)", fontsize=10)
    return fig if path is None else save_figure(fig, path)


def plot_diagnostics(columns: Mapping[str, np.ndarray], g: RunGeometry,
                     summary: Mapping[str, Any], path: Path | None = None) -> Any:
    """Wheels against the limit, eta against delta, the barrier margin, the range-rate: only the
    panels that have data (a law without delta, such as Cao et al.'s, has no eta and no margin);
    the title names any left out."""
    t = columns["t_s"]
    barrier_eta = np.where(columns["inside_aux"], np.nan, columns["eta"])  # defined for r >= r_a
    margin_values = g.delta**2 - barrier_eta**2
    drawers = [("wheels", True, _wheels_panel),
               ("eta", bool(np.isfinite(barrier_eta).any()) and math.isfinite(g.delta),
                _eta_panel),
               ("barrier margin", bool(np.isfinite(margin_values).any()), _margin_panel),
               ("range rate", True, _range_rate_panel)]
    shown = [(name, draw) for name, has, draw in drawers if has]
    left_out = [name for name, has, _ in drawers if not has]
    fig = Figure(figsize=(12.0, 7.0 if len(shown) > 2 else 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(math.ceil(len(shown) / 2), 2, sharex=True)).ravel()
    inside = columns["range_m"] < g.auxiliary_m
    for ax, (_name, draw) in zip(axes, shown, strict=False):
        draw(ax, columns, g, barrier_eta)
        shade_inside(ax, t, inside)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        ax.set_xlim(t[0], t[-1])
        ax.set_xlabel("time t [s]")
    for ax in axes[len(shown):]:
        ax.set_visible(False)
    note = f"   (no {' or '.join(left_out)} panel: no data, the law has no δ)" if left_out else ""
    fig.suptitle(figure_title(g, summary) + "   (shaded: inside $C_a$)" + note, fontsize=10)
    return fig if path is None else save_figure(fig, path)


def _wheels_panel(wheels: Any, columns: Mapping[str, np.ndarray], g: RunGeometry,
                  _eta: np.ndarray) -> None:
    t = columns["t_s"]
    wheels.plot(t, columns["wheel_left_cmd_mps"], lw=0.8, color=rgb01(ROBOT_RGB),
                label="left command")
    wheels.plot(t, columns["wheel_right_cmd_mps"], lw=0.8, color=(1.0, 0.5, 0.05),
                label="right command")
    wheels.plot(t, columns["wheel_left_mps"], lw=0.8, ls=":", color=(0.09, 0.75, 0.81),
                label="left rim")
    wheels.plot(t, columns["wheel_right_mps"], lw=0.8, ls=":", color=rgb01(SAFETY_RGB),
                label="right rim")
    hline(wheels, g.wheel_limit_mps, f"±limit {g.wheel_limit_mps:.4g} m/s", REFERENCE_RGB)
    hline(wheels, -g.wheel_limit_mps, "", REFERENCE_RGB)
    speeds = np.concatenate([columns[k] for k in ("wheel_left_cmd_mps", "wheel_right_cmd_mps",
                                                    "wheel_left_mps", "wheel_right_mps")])
    low = min(0.0, float(np.nanmin(speeds)))
    wheels.set_ylim(low - 0.05, max(g.wheel_limit_mps, float(np.nanmax(speeds))) + 0.05)
    wheels.set_ylabel("wheel speed [m/s]")
    wheels.set_title("Wheel commands and rim speeds", fontsize=10)


def _eta_panel(eta: Any, columns: Mapping[str, np.ndarray], g: RunGeometry,
               barrier_eta: np.ndarray) -> None:
    t = columns["t_s"]
    eta.plot(t, barrier_eta, lw=1.0, color=rgb01(ROBOT_RGB), label="η (controller)")
    if np.isfinite(columns["eta_true"]).any() and np.any(columns["eta_true"] != 0):
        eta.plot(t, columns["eta_true"], lw=0.8, ls=":", color=rgb01(MEASURED_RGB),
                 label="η (true)")
    hline(eta, g.delta, f"δ = {g.delta:g}", SAFETY_RGB)
    eta.set_ylabel("η [-]")
    eta.set_title("Equilibrium function η against the barrier δ", fontsize=10)


def _margin_panel(margin: Any, columns: Mapping[str, np.ndarray], g: RunGeometry,
                  barrier_eta: np.ndarray) -> None:
    margin.plot(columns["t_s"], g.delta**2 - barrier_eta**2, lw=1.0, color=rgb01(ROBOT_RGB),
                label="δ² − η²")
    hline(margin, 0.0, "barrier", SAFETY_RGB, "-")
    margin.set_ylabel("δ² − η² [-]")
    margin.set_title("Barrier margin (must stay > 0)", fontsize=10)


def _range_rate_panel(rdot: Any, columns: Mapping[str, np.ndarray], g: RunGeometry,
                      _eta: np.ndarray) -> None:
    t = columns["t_s"]
    if "range_rate_true_mps" in columns:
        true_rate, true_label = columns["range_rate_true_mps"], "true"
    else:
        true_rate, true_label = np.gradient(columns["range_m"], t), "true (from r(t))"
    rdot.plot(t, columns["range_rate_est_mps"], lw=0.8, color=rgb01(ROBOT_RGB), label="estimate")
    rdot.plot(t, true_rate, lw=0.8, ls=":", color=rgb01(TARGET_RGB), label=true_label)
    rdot.set_ylabel("range rate [m/s]")
    rdot.set_title("Range-rate estimate", fontsize=10)


def run_figures(columns: Mapping[str, np.ndarray], g: RunGeometry,
                summary: Mapping[str, Any]) -> list[Figure]:
    """The three figures of ``plot_run`` as matplotlib ``Figure`` objects, not written."""
    return [plot(columns, g, summary) for plot in
            (plot_trajectory, plot_range_bearing_control, plot_diagnostics)]


def plot_run(run_dir: str | Path) -> list[Path]:
    """Write the run's PNG figures into its folder; returns their paths (``FIGURE_NAMES``; a
    fleet's folder: ``plots_fleet.FLEET_FIGURE_NAMES``)."""
    run_dir = Path(run_dir)
    from twin.recording.damage_fleet import is_fleet_folder

    if is_fleet_folder(run_dir):
        from twin.recording.plots_fleet import plot_fleet_run

        return plot_fleet_run(run_dir)
    columns, geometry, summary = load_run(run_dir)
    trajectory, panels, diagnostics = (run_dir / name for name in FIGURE_NAMES)
    return [
        plot_trajectory(columns, geometry, summary, trajectory),
        plot_range_bearing_control(columns, geometry, summary, panels),
        plot_diagnostics(columns, geometry, summary, diagnostics),
    ]
