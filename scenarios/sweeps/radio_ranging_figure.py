"""The figure of the ``radio_ranging`` sweep: where the paper's guarantee stops holding.

    twin sweep scenarios/sweeps/radio_ranging.toml --out logs/sweeps/radio_ranging
    python scenarios/sweeps/radio_ranging_figure.py logs/sweeps/radio_ranging \
        docs/figures/radio_ranging.png

One column per estimator, one heat map per row over radio noise (x) and reading rate (y):
the worst closest approach of the runs at that point [m] (red below r_s = 0.4 m; green is far
from the target, which with a noisy estimate also means not on the circle), the share of
runs that breached r_s, the median RMS range-rate error [m/s] and the median distance of the
final range (last 10 s) from r_d = 1 m [m] (both on a log colour scale). Prints the same as a
table.
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

KINDS = ("euler_loop", "euler_stamp", "kalman", "alpha_beta", "line_fit")
SAFETY_M = 0.4
DESIRED_M = 1.0
ROWS = 4


def load(folder: Path) -> dict[tuple[str, float, float], list[dict[str, str]]]:
    """Rows of results.csv by (estimator kind, rate [Hz], noise [m])."""
    groups: dict[tuple[str, float, float], list[dict[str, str]]] = defaultdict(list)
    with (folder / "results.csv").open() as f:
        for row in csv.DictReader(f):
            key = (row["estimator.kind"], float(row["ranging.rate_hz"]),
                   float(row["ranging.noise_std_m"]))
            groups[key].append(row)
    return groups


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else np.nan


def cell(rows: list[dict[str, str]]) -> tuple[float, float, float, float, int]:
    """(worst closest approach [m], breach share, median RMS range-rate error [m/s], median
    |final range - r_d| [m], failed runs)."""
    done = [r for r in rows if r["status"] == "ok"]
    if not done:
        return np.nan, np.nan, np.nan, np.nan, len(rows)
    closest = min(float(r["min_range_m"]) for r in done)
    breached = sum(r["safe"] != "true" for r in done) / len(done)
    errors = [float(r["range_rate_error_rms_mps"]) for r in done if r["range_rate_error_rms_mps"]]
    final = [abs(float(r["final_range_m"]) - DESIRED_M) for r in done if r["final_range_m"]]
    return closest, breached, _median(errors), _median(final), len(rows) - len(done)


def main(folder: Path, out: Path) -> None:
    groups = load(folder)
    rates = sorted({k[1] for k in groups})
    noises = sorted({k[2] for k in groups})
    kinds = [k for k in KINDS if any(g[0] == k for g in groups)]
    grids = np.full((ROWS, len(kinds), len(rates), len(noises)), np.nan)
    print(f"{'kind':12s} {'rate':>6s} {'noise':>6s} {'runs':>4s} {'closest':>8s} {'breach':>6s} "
          f"{'rdot_rms':>8s} {'final_err':>9s}")
    for (kind, rate, noise), rows in sorted(groups.items()):
        c = cell(rows)
        i, j, k = kinds.index(kind), rates.index(rate), noises.index(noise)
        grids[:, i, j, k] = c[:ROWS]
        print(f"{kind:12s} {rate:6g} {noise:6g} {len(rows):4d} {c[0]:8.3f} {c[1]:6.2f} "
              f"{c[2]:8.3f} {c[3]:9.3f}" + (f"  ({c[4]} failed)" if c[4] else ""))
    fig, axes = plt.subplots(ROWS, len(kinds), figsize=(3.1 * len(kinds), 11), squeeze=False,
                             constrained_layout=True)
    titles = ("worst closest approach [m]", "runs that breached r_s", "median RMS rdot error [m/s]",
              "median |final r - r_d| [m]")
    maps = (("RdYlGn", SAFETY_M - 0.25, SAFETY_M + 0.45), ("Reds", 0.0, 1.0),
            ("YlOrRd", None, None), ("YlOrRd", None, None))
    for m in range(ROWS):
        cmap, lo, hi = maps[m]
        values = grids[m]
        if m >= 2:
            values = np.log10(np.maximum(values, 1e-3))
            lo, hi = np.nanmin(values), np.nanmax(values)
        for i, kind in enumerate(kinds):
            ax = axes[m][i]
            ax.imshow(values[i], origin="lower", cmap=cmap, vmin=lo, vmax=hi, aspect="auto")
            for j in range(len(rates)):
                for k in range(len(noises)):
                    v = grids[m, i, j, k]
                    text = "" if np.isnan(v) else (f"{v:.0%}" if m == 1 else f"{v:.2f}")
                    ax.text(k, j, text, ha="center", va="center", fontsize=8)
            ax.set_xticks(range(len(noises)), [f"{100 * n:g}" for n in noises])
            ax.set_yticks(range(len(rates)), [f"{r:g}" for r in rates])
            if m == 0:
                ax.set_title(kind)
            if m == ROWS - 1:
                ax.set_xlabel("radio noise std [cm]")
            if i == 0:
                ax.set_ylabel(f"{titles[m]}\nreadings [Hz]")
    fig.suptitle("Paper's BLF law with range from a radio (r_s = 0.4 m): "
                 f"{sum(len(r) for r in groups.values())} runs of 60 s, starts in Theta")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: radio_ranging_figure.py SWEEP_FOLDER OUT.png")
    main(Path(sys.argv[1]), Path(sys.argv[2]))
