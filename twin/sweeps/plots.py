"""The sweep report's figures (matplotlib, Agg): initial-condition plane, closest approach, entries.

- ``plane.png``: initial range r0 [m] against initial bearing theta0 [deg], one panel per grid
  point (every one; titles wrapped to the panel's width, with the point's breach count and rate
  and its 95 % Wilson interval), coloured by closest approach (red
  below r_s, green above, every marker outlined so it reads on the shaded Theta), with the
  boundary of Theta (eta = delta, and r = r_a) drawn; o safe, x breached, grey square failed.
- ``closest_approach.png``: histogram of closest approach, certified and not, with r_s and r_a.
- ``aux_entries.png``: entries into C_a against kappa / threshold, by regime (Theorem 6 / proven);
  the runs with more than one entry at kappa >= threshold as a count, rate and 95 % interval.
- ``by_grid.png``: per value of each grid key (numeric or not, e.g. ``estimator.kind``), the
  worst closest approach and the breach rate with its 95 % Wilson interval (error bars); the
  legend sits below the axes.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twin.sweeps.intervals import wilson
from twin.sweeps.table import is_breach, is_failed, is_number
from twin.sweeps.theta import clockwise_bearing, theta_region

Row = Mapping[str, Any]
MAX_PANELS = 48
"""Most grid points drawn in plane.png; the title names any left out (none in shipped sweeps)."""
TITLE_CHARS = 44
"""A plane panel's title is wrapped at this many characters (a 4.6 inch panel at 9 pt)."""


@dataclass(frozen=True)
class Panel:
    """One grid point: its title, its rows and the geometry that fixes Theta there."""

    title: str
    rows: Sequence[Row]
    circles: Any
    delta: float
    direction: str


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finite(rows: Sequence[Row], key: str) -> list[Row]:
    return [r for r in rows if is_number(r.get(key))]


def plot_plane(path: Path, panels: Sequence[Panel], safety_m: float) -> Path:
    """The initial-condition plane with the boundary of Theta; see the module docstring."""
    plt = _pyplot()
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.lines import Line2D

    shown = list(panels)[:MAX_PANELS]
    cols = 4 if len(shown) > 9 else max(min(len(shown), 3), 1)
    nrows = math.ceil(len(shown) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols + 1.2, 3.9 * nrows + 0.8),
                             squeeze=False, layout="constrained")
    done = [r for p in shown for r in _finite(p.rows, "min_range_m") if not is_failed(r)]
    values = [r["min_range_m"] for r in done] or [safety_m]
    low, high = min(min(values), safety_m - 1e-3), max(max(values), safety_m + 1e-3)
    norm = TwoSlopeNorm(vmin=low, vcenter=safety_m, vmax=high)
    mappable = None
    for ax, panel in zip(axes.flat, shown, strict=False):
        mappable = _plane_panel(ax, panel, norm) or mappable
    for ax in list(axes.flat)[len(shown):]:
        ax.set_visible(False)
    if mappable is not None:
        bar = fig.colorbar(mappable, ax=axes, shrink=0.8)
        bar.set_label(f"closest approach [m] (colour change at r_s = {safety_m:g} m)")
    handles = [
        Line2D([], [], color="navy", lw=1.2, label="boundary of Theta: eta = delta, and r = r_a"),
        Line2D([], [], ls="", marker="o", color="tab:green", label="safe"),
        Line2D([], [], ls="", marker="X", color="tab:red", mec="k", label="breached r_s"),
        Line2D([], [], ls="", marker="s", color="0.6", label="failed"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=8)
    more = ""
    if len(panels) > len(shown):
        left = ", ".join(p.title for p in panels[len(shown):])
        more = (f"\n(first {len(shown)} of {len(panels)} grid points; left out: "
                f"{textwrap.shorten(left, 120)})")
    fig.suptitle(f"Initial conditions of {len(shown)} grid point(s), coloured by closest "
                 "approach; Theta shaded" + more)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _plane_panel(ax: Any, panel: Panel, norm: Any) -> Any:
    rows = _finite(_finite(panel.rows, "initial_range_m"), "initial_bearing_rad")
    r0 = np.array([r["initial_range_m"] for r in rows] or [panel.circles.desired_m])
    theta = np.degrees([r["initial_bearing_rad"] for r in rows] or [math.pi / 2])
    r_a = panel.circles.auxiliary_m
    r_lo, r_hi = min(r0.min(), r_a) * 0.95, max(r0.max(), panel.circles.desired_m) * 1.05
    t_lo, t_hi = min(0.0, theta.min()), max(180.0, theta.max())
    _theta_boundary(ax, panel, (r_lo, r_hi), (t_lo, t_hi))
    mappable = None
    counts = {}
    for kind, marker in (("safe", "o"), ("breached", "X")):
        pick = [r for r in rows if not is_failed(r) and (is_breach(r) == (kind == "breached"))]
        pick = _finite(pick, "min_range_m")
        counts[kind] = len(pick)
        if pick:
            mappable = ax.scatter(
                [r["initial_range_m"] for r in pick],
                np.degrees([r["initial_bearing_rad"] for r in pick]),
                c=[r["min_range_m"] for r in pick], cmap="RdYlGn", norm=norm, marker=marker,
                s=26 if kind == "safe" else 46, edgecolors="k", linewidths=0.6, zorder=3,
            )
    failed = [r for r in rows if is_failed(r)]
    if failed:
        ax.scatter([r["initial_range_m"] for r in failed],
                   np.degrees([r["initial_bearing_rad"] for r in failed]), marker="s", s=20,
                   color="0.6", zorder=3)
    wrapped = "\n".join(textwrap.wrap(panel.title, TITLE_CHARS)) or panel.title
    breach = wilson(counts["breached"], counts["safe"] + counts["breached"])
    title = f"{wrapped}\n{counts['safe']} safe, {counts['breached']} breached ({breach.short()})"
    title += f", {len(failed)} failed" if failed else ""
    ax.set(xlim=(r_lo, r_hi), ylim=(t_lo, t_hi), xlabel="initial range r0 [m]",
           ylabel="initial bearing theta0 [deg]")
    ax.set_title(title, fontsize=9)
    return mappable


def _theta_boundary(ax: Any, panel: Panel, r_span: tuple, t_span: tuple) -> None:
    r = np.linspace(max(r_span[0], panel.circles.auxiliary_m), r_span[1], 240)
    theta_deg = np.linspace(t_span[0], t_span[1], 240)
    theta_cw = clockwise_bearing(np.radians(theta_deg), panel.direction)
    if math.isfinite(panel.delta):
        region = theta_region(panel.circles, panel.delta, r, np.asarray(theta_cw))
        ax.contourf(r, theta_deg, region, levels=[-np.inf, 0.0], colors=["#e4e4ee"], zorder=0)
        ax.contour(r, theta_deg, region, levels=[0.0], colors="navy", linewidths=1.2, zorder=1)
    ax.axvline(panel.circles.auxiliary_m, color="navy", ls="--", lw=0.8, zorder=1)


def plot_closest(path: Path, rows: Sequence[Row], safety_m: float, auxiliary_m: float) -> Path:
    """Histogram of closest approach, certified and not, with r_s and r_a marked."""
    plt = _pyplot()
    done = _finite([r for r in rows if not is_failed(r)], "min_range_m")
    fig, ax = plt.subplots(figsize=(7, 4))
    groups = [
        ([r["min_range_m"] for r in done if r.get("certified") is True], "certified", "tab:blue"),
        ([r["min_range_m"] for r in done if r.get("certified") is not True], "not certified",
         "tab:orange"),
    ]
    values = [v for g, _, _ in groups for v in g]
    if values:
        bins = np.linspace(min(min(values), safety_m), max(values), 40)
        ax.hist([g for g, _, _ in groups], bins=bins, stacked=True,
                label=[f"{name} ({len(g)})" for g, name, _ in groups],
                color=[c for _, _, c in groups])
    ax.axvline(safety_m, color="red", lw=1.5, label=f"r_s = {safety_m:g} m")
    ax.axvline(auxiliary_m, color="0.3", ls="--", lw=1, label=f"r_a = {auxiliary_m:g} m")
    ax.set(xlabel="closest approach min r [m]", ylabel="runs", title="Closest approach to H")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_entries(path: Path, rows: Sequence[Row]) -> Path:
    """Entries into C_a against kappa / kappa_thr, coloured by regime (see ``report.entry_counts``);
    shaded: kappa >= kappa_thr, where Theorem 6 as printed allows at most one entry."""
    plt = _pyplot()
    done = [r for r in _finite(rows, "kappa_ratio") if not is_failed(r)]
    done = [r for r in done if isinstance(r.get("aux_entries"), int)]
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    if done:
        ratio = np.array([r["kappa_ratio"] for r in done])
        entries = np.array([r["aux_entries"] for r in done])
        proven = np.array([r.get("single_entry_proven") is True for r in done])
        ax.axvspan(1.0, max(ratio.max() * 1.1, 1.1), color="#e6f2e6", zorder=0,
                   label="kappa >= kappa_thr: at most one entry by Theorem 6")
        groups = (
            (ratio < 1.0, "kappa < kappa_thr", "tab:blue"),
            ((ratio >= 1.0) & ~proven, "Theorem 6 only (kappa < k V delta^2)", "tab:orange"),
            (proven, "proven: kappa >= k V delta^2", "tab:green"),
        )
        for mask, label, colour in groups:
            if mask.any():
                ax.scatter(ratio[mask], entries[mask], s=20, alpha=0.65, color=colour,
                           label=f"{label} ({int(mask.sum())})", zorder=2)
        wrong = (ratio >= 1.0) & (entries > 1)
        if wrong.any():
            share = wilson(int(wrong.sum()), int((ratio >= 1.0).sum()))
            ax.scatter(ratio[wrong], entries[wrong], s=70, facecolors="none", edgecolors="red",
                       label=f"more than one entry at kappa >= kappa_thr ({share.count}/"
                       f"{share.runs}: {share.short()})", zorder=3)
        if ratio.max() / max(ratio.min(), 1e-12) > 20:
            ax.set_xscale("log")
        ax.axhline(1, color="0.4", lw=0.8, ls=":")
    else:
        ax.text(0.5, 0.5, "no finished run started in Theta (no kappa threshold)", ha="center",
                transform=ax.transAxes)
    ax.axvline(1.0, color="green", lw=1.2)
    ax.set(xlabel="kappa / kappa_thr,  kappa_thr = k V delta^2 exp(-2 W(0))",
           ylabel="entries into C_a", title="Auxiliary-circle entries against the kappa threshold")
    if ax.get_legend_handles_labels()[0]:  # a legend only when something carries a label
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_by_grid(
    path: Path, rows: Sequence[Row], grid_keys: Sequence[str], safety_m: float
) -> Path:
    """For each grid key (numeric values in order, others by name): the worst closest approach
    (certified and not, lines) and the breach rate of the finished runs with its 95 % Wilson
    interval (bars with error bars, the count over each bar); the legend below the axes."""
    plt = _pyplot()
    keys = [k for k in grid_keys if any(r.get(k) is not None for r in rows)]
    count = max(len(keys), 1)
    widest = max((len({str(r.get(k)) for r in rows}) for k in keys), default=1)
    width = max(6.5, 0.6 * widest + 3.0)
    fig, axes = plt.subplots(1, count, figsize=(width * count, 4.8), squeeze=False,
                             layout="constrained")
    for ax, key in zip(axes.flat, keys, strict=False):
        values = _ordered({r.get(key) for r in rows})
        x = np.arange(len(values))
        rate_ax = ax.twinx()
        sides = [side for side in (("certified", True, "tab:blue"),
                                   ("not certified", False, "tab:orange"))
                 if any((r.get("certified") is True) == side[1] for r in rows)]
        for offset, (name, certified, colour) in enumerate(sides):
            offset = offset if len(sides) > 1 else 0.5  # one side: its bars centred
            worst, rate, low, high, labels = [], [], [], [], []
            for value in values:
                group = [r for r in rows if r.get(key) == value and (r.get("certified") is True)
                         == certified]
                done = _finite([r for r in group if not is_failed(r)], "min_range_m")
                worst.append(min((r["min_range_m"] for r in done), default=np.nan))
                interval = wilson(sum(is_breach(r) for r in done), len(done))
                rate.append(interval.rate if interval.runs else 0.0)
                low.append(interval.rate - interval.low if interval.runs else 0.0)
                high.append(interval.high - interval.rate if interval.runs else 0.0)
                labels.append(f"{interval.count}/{interval.runs}")
            ax.plot(x, worst, "o-", color=colour, label=f"worst closest approach, {name}")
            bars = rate_ax.bar(x + (offset - 0.5) * 0.36, rate, width=0.36, color=colour,
                               alpha=0.35, yerr=[low, high], capsize=3, ecolor=colour,
                               label=f"breach rate, {name} (95 % CI)")
            rate_ax.bar_label(bars, labels=labels, fontsize=6, padding=2)
        ax.axhline(safety_m, color="red", lw=1.2, label=f"r_s = {safety_m:g} m")
        ax.set_xticks(x, [_tick(v) for v in values], rotation=30 if len(values) > 5 else 0)
        ax.set(xlabel=key, ylabel="worst closest approach [m] (lines)", title=f"by {key}")
        rate_ax.set_ylabel("breach rate of finished runs (bars)")
        rate_ax.set_ylim(0, 1.12)
        ax.set_zorder(rate_ax.get_zorder() + 1)
        ax.patch.set_visible(False)
        handles = ax.get_legend_handles_labels()[0] + rate_ax.get_legend_handles_labels()[0]
        ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2),
                  ncols=2, frameon=False)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _ordered(values: set) -> list:
    """Grid values in order: numbers ascending, then the others by their text."""
    numbers = sorted(v for v in values if is_number(v))
    return numbers + sorted((v for v in values if not is_number(v)), key=str)


def _tick(value: Any) -> str:
    return f"{value:g}" if is_number(value) else str(value)
