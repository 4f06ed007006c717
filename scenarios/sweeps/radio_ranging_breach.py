"""Breach rates of the radio-ranging sweeps with their 95 % Wilson intervals: tables and figures.

    python scenarios/sweeps/radio_ranging_breach.py table logs/sweeps/radio_ranging_noise \
        estimator.kind ranging.noise_std_m
    python scenarios/sweeps/radio_ranging_breach.py noise docs/figures/radio_ranging_noise.png \
        logs/sweeps/radio_ranging_noise [logs/sweeps/radio_ranging_noise_60s]
    python scenarios/sweeps/radio_ranging_breach.py ablation \
        docs/figures/radio_ranging_ablation.png \
        logs/sweeps/radio_ranging_ablation logs/sweeps/radio_ranging_delay \
        logs/sweeps/radio_ranging_floor

Only finished runs started inside Theta count (the sweep's ``in_theta`` column); a run breached
when it was not ``safe`` (its closest approach went below r_s). ``table`` prints one markdown row
per value of the given keys: breached/runs, the rate and its 95 % Wilson score interval
(``twin.sweeps.intervals``), the worst and median closest approach [m], the median RMS error of
the radio's readings (the trace's ``range_meas_m``, not the filter's r) and of the rdot the law
got (``range_rate_est_mps``), both against the truth. ``noise`` draws the breach rate
against the radio's noise for each estimator, with the intervals as error bars (a second folder:
the same sweep with longer runs, dashed). ``ablation`` draws, per filter and noise level, the
rate of each ablation of docs/ranging-finding.md with its interval.
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from twin.sweeps.intervals import Rate, wilson

KINDS = ("euler_loop", "euler_stamp", "kalman", "alpha_beta", "line_fit")
FILTERS = ("kalman", "alpha_beta", "line_fit")


def rows_in_theta(folder: Path) -> list[dict[str, str]]:
    """The finished runs of a sweep's results.csv that started inside Theta."""
    with (Path(folder) / "results.csv").open() as f:
        return [r for r in csv.DictReader(f) if r["status"] == "ok" and r["in_theta"] == "true"]


def value(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def groups(rows: Sequence[dict[str, str]], keys: Sequence[str]) -> dict[tuple, list[dict]]:
    """Rows by the values of ``keys`` (numbers as floats)."""
    out: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        out[tuple(value(r[k]) for k in keys)].append(r)
    return dict(out)


def breach_rate(rows: Sequence[dict[str, str]]) -> Rate:
    """Runs that breached r_s of ``rows``, with the 95 % Wilson interval."""
    return wilson(sum(r["safe"] != "true" for r in rows), len(rows))


def _median(rows: Sequence[dict[str, str]], key: str) -> float:
    values = [float(r[key]) for r in rows if r[key] not in ("", "nan")]
    return float(np.median(values)) if values else float("nan")


def table(folder: Path, keys: Sequence[str]) -> str:
    """The markdown table of ``table`` (module docstring)."""
    lines = [f"| {' | '.join(keys)} | breached (95 % CI) | worst closest [m] | median closest [m] "
             "| median RMS reading error [m] | median RMS error of the law's rdot [m/s] |",
             "|" + " --- |" * len(keys) + " ---: | ---: | ---: | ---: | ---: |"]
    for key, rows in sorted(groups(rows_in_theta(folder), keys).items()):
        closest = [float(r["min_range_m"]) for r in rows]
        lines.append(f"| {' | '.join(f'{v:g}' if isinstance(v, float) else v for v in key)} | "
                     f"{breach_rate(rows).text()} | {min(closest):.3f} | "
                     f"{float(np.median(closest)):.3f} | "
                     f"{_median(rows, 'range_error_rms_m'):.3f} | "
                     f"{_median(rows, 'range_rate_error_rms_mps'):.3f} |")
    return "\n".join(lines)


def _bars(rate: Rate) -> tuple[float, float, float]:
    """(rate, distance down to the interval's low end, up to its high end)."""
    return rate.rate, rate.rate - rate.low, rate.high - rate.rate


def noise_figure(out: Path, folders: Sequence[Path]) -> None:
    """Breach rate against noise, one line per estimator, error bars the 95 % intervals."""
    fig, ax = plt.subplots(figsize=(7.5, 4.6), constrained_layout=True)
    colours = dict(zip(KINDS, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    runs_per_cell = set()
    for f_i, folder in enumerate(folders):
        cells = groups(rows_in_theta(folder), ("estimator.kind", "ranging.noise_std_m"))
        duration = round(float(next(iter(cells.values()))[0]["duration_s"]))
        for j, kind in enumerate(KINDS):
            noises = sorted(n for k, n in cells if k == kind)
            if not noises:
                continue
            rates = [breach_rate(cells[(kind, n)]) for n in noises]
            runs_per_cell.update(r.runs for r in rates)
            y, lo, hi = np.array([_bars(r) for r in rates]).T
            x = 100 * np.array(noises) + (j - 2) * 0.35 + f_i * 0.15
            ax.errorbar(x, 100 * y, yerr=100 * np.vstack([lo, hi]), marker="o" if f_i == 0 else "s",
                        ls="-" if f_i == 0 else "--", color=colours[kind], capsize=3,
                        mfc=colours[kind] if f_i == 0 else "white",
                        label=f"{kind} ({duration:g} s runs)")
    ax.set_xlabel("radio range noise std [cm] (50 Hz, 5 ms latency)")
    ax.set_ylabel("runs that breached r_s [%]")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    n = "/".join(str(v) for v in sorted(runs_per_cell))
    ax.set_title(f"Paper's BLF law with range from a radio: {n} starts in Theta per point, "
                 "95 % Wilson intervals", fontsize=9)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)


def ablation_cells(ablation: Path, floor: Path) -> dict[str, dict[tuple, Rate]]:
    """Condition -> (filter, noise) -> breach rate, for the ablation figure."""
    out: dict[str, dict[tuple, Rate]] = defaultdict(dict)
    names = {"none": "filter (r, rdot), floor 0.05", "range_noise_only": "filter r, true rdot",
             "rate_noise_only": "true r, filter rdot"}
    for (mode, kind, noise), rows in groups(rows_in_theta(ablation), (
            "ablation.mode", "estimator.kind", "ranging.noise_std_m")).items():
        out[names[mode]][(kind, noise)] = breach_rate(rows)
    for (floor_value, kind, noise), rows in groups(rows_in_theta(floor), (
            "controller.barrier_floor", "estimator.kind", "ranging.noise_std_m")).items():
        out[f"floor {floor_value:g}"][(kind, noise)] = breach_rate(rows)
    return dict(out)


def ablation_figure(out: Path, ablation: Path, delay: Path, floor: Path) -> None:
    """Left: per noise level, a bar per filter for each ablation; right: the true pair fed late
    (no estimate reaches the law, so one bar per delay). Error bars: the 95 % intervals."""
    data = ablation_cells(ablation, floor)
    order = ["filter (r, rdot), floor 0.05", "filter r, true rdot", "true r, filter rdot",
             *sorted((c for c in data if c.startswith("floor")), key=lambda c: float(c.split()[1]))]
    noises = sorted({n for c in data.values() for _, n in c})
    kinds = [k for k in FILTERS if any(k == kk for c in data.values() for kk, _ in c)]
    fig, axes = plt.subplots(1, len(noises) + 1, figsize=(5.2 * (len(noises) + 1), 4.6),
                             squeeze=False, constrained_layout=True, sharey=True)
    width = 0.8 / len(kinds)
    runs = set()
    for ax, noise in zip(axes[0, :-1], noises, strict=True):
        for j, kind in enumerate(kinds):
            rates = [data[c].get((kind, noise)) for c in order]
            runs.update(r.runs for r in rates if r)
            y, lo, hi = np.array([_bars(r) if r else (np.nan,) * 3 for r in rates]).T
            x = np.arange(len(order)) + (j - (len(kinds) - 1) / 2) * width
            ax.bar(x, 100 * y, width, yerr=100 * np.vstack([lo, hi]), capsize=2, label=kind)
        ax.set_xticks(range(len(order)), order, rotation=25, ha="right", fontsize=8)
        ax.set_title(f"radio noise {100 * noise:g} cm, 50 Hz", fontsize=9)
        ax.legend(fontsize=8)
    delays = groups(rows_in_theta(delay), ("ablation.delay_s",))
    keys = sorted(delays)
    rates = [breach_rate(delays[k]) for k in keys]
    runs.update(r.runs for r in rates)
    y, lo, hi = np.array([_bars(r) for r in rates]).T
    ax = axes[0, -1]
    ax.bar(range(len(keys)), 100 * y, 0.7, yerr=100 * np.vstack([lo, hi]), capsize=2,
           color="grey")
    ax.set_xticks(range(len(keys)), [f"{k[0]:g}" for k in keys], fontsize=8)
    ax.set_xlabel("delay of the true (r, rdot) [s] (no noise reaches the law)")
    ax.set_title("true pair fed late", fontsize=9)
    for a in axes[0]:
        a.set_ylim(0, 105)
        a.grid(axis="y", alpha=0.3)
    axes[0, 0].set_ylabel("runs that breached r_s [%]")
    fig.suptitle(f"What breaks the paper's law: {'/'.join(map(str, sorted(runs)))} starts in "
                 "Theta per bar, 30 s runs, 95 % Wilson intervals", fontsize=10)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)


def main(argv: Sequence[str]) -> None:
    if len(argv) >= 2 and argv[0] == "table":
        print(table(Path(argv[1]), argv[2:]))
    elif len(argv) in (3, 4) and argv[0] == "noise":
        noise_figure(Path(argv[1]), [Path(a) for a in argv[2:]])
    elif len(argv) == 5 and argv[0] == "ablation":
        ablation_figure(Path(argv[1]), *(Path(a) for a in argv[2:]))
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
