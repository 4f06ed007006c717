"""The tight Theorem 6 constant on a grid of starts covering Theta (docs/theorem6.md).

    python scenarios/sweeps/theorem6_kappa.py OUT_DIR [--geometry paper|wide]
        [--r-step-m 0.05] [--theta-step-deg 5] [--rel-tol 1e-3]

For every start of a rectangular (r0, theta0) grid in Theta (plus layers at eta0 / delta = 0.9,
0.98, 0.995, 0.999 next to Theta's boundary, both sides of theta = pi/2), bisects for the least
kappa giving at most one entry into C_a with the ideal reference model
(``twin.control.kappa_bisection``), and compares it with the paper's threshold
k V delta^2 e^(-2 W(0)) and with k V delta^2. Then: the worst start's bracket re-checked at
dt = 1 ms; a fine kappa scan at a few starts (is {N <= 1} an interval [kappa*, inf)?); N just
below and above kappa* at the worst start. Writes OUT_DIR/theorem6_kappa_<geometry>.csv (one
row per start), .json (the summary) and .png (the figure), and prints the summary. Pure
Python, one process, no MuJoCo.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from twin.control import (
    Circles,
    KappaBracket,
    certify,
    count_entries,
    least_single_entry_kappa,
    scan_entries,
    single_entry_is_upward_closed,
    theta_grid,
)
from twin.control.phi import phi

GEOMETRIES = {
    # name: (circles, V [m/s], delta, the paper's own start (r0 [m], theta0 [rad]) or None)
    "paper": (Circles(1.0, 0.7, 0.4), 0.6, 0.5, (math.hypot(1.0, 0.8), math.radians(38.0))),
    "wide": (Circles(1.2, 0.8, 0.5), 0.6, 0.45, None),
}
COUNTEREXAMPLE = (1.6, 2.3)
"""The start of certificate.py's counterexample (two entries at 1.001 x the threshold)."""
BOUNDARY_FRACTIONS = (0.9, 0.98, 0.995, 0.999)
"""eta0 / delta of the layers next to Theta's boundary (where the paper's threshold -> 0)."""
KAPPA_MIN = 1e-3
SCAN_POINTS = 61
FINE_POINTS = 41


def boundary_layer(circles: Circles, delta: float, r_step_m: float,
                   fraction: float) -> list[tuple[float, float]]:
    """Starts at eta0 = fraction delta: theta0 = asin(s) and pi - asin(s),
    s = 1 + phi(r0) - eta0, for r0 on the grid where 0 < s < 1."""
    out = []
    i, r = 0, circles.auxiliary_m
    while r <= circles.desired_m or phi(r, circles) < delta:
        s = 1.0 + phi(r, circles) - fraction * delta
        if 0.0 < s < 1.0:
            out += [(r, math.asin(s)), (r, math.pi - math.asin(s))]
        i += 1
        r = circles.auxiliary_m + i * r_step_m
    return out


def row(b: KappaBracket, layer: str) -> dict[str, object]:
    """One CSV row of a start's bracket."""
    return {
        "layer": layer, "r0_m": b.r0_m, "theta0_rad": b.theta0_rad,
        "theta0_deg": math.degrees(b.theta0_rad), "eta0": b.eta0,
        "kappa_threshold": b.kappa_threshold, "kappa_proof": b.kappa_proof,
        "kappa_low": b.kappa_low, "kappa_tight": b.kappa_high, "status": b.status,
        "ratio_to_threshold": b.kappa_high / b.kappa_threshold,
        "ratio_to_proof": b.kappa_high / b.kappa_proof,
        "entries_at_threshold": "", "evaluations": len(b.evaluations),
    }


def scan(circles, V, delta, start, kappa_star, kappa_proof) -> dict[str, object]:
    """Fine scans of N(kappa) at one start: log-spaced over [KAPPA_MIN, kappa_proof] and
    linear over kappa* +- 5 %."""
    coarse = np.geomspace(KAPPA_MIN, kappa_proof, SCAN_POINTS)
    fine = np.linspace(0.95 * kappa_star, 1.05 * kappa_star, FINE_POINTS)
    counts = scan_entries(circles, V, delta, *start, [*coarse, *fine])
    ordered = sorted(counts, key=lambda c: c.kappa)
    return {
        "r0_m": start[0], "theta0_rad": start[1], "kappa_tight": kappa_star,
        "upward_closed": single_entry_is_upward_closed(counts),
        "all_final": all(c.final for c in counts),
        "entries_by_kappa": [[c.kappa, c.entries] for c in ordered],
    }


def around(circles, V, delta, b: KappaBracket, rel: float) -> dict[str, object]:
    """N, closest approach and entry bearings at kappa* (1 -+ rel) and at the start's paper
    threshold, at dt = 1 ms."""
    out = {}
    for name, kappa in (("below", b.kappa_high * (1 - rel)), ("above", b.kappa_high * (1 + rel)),
                        ("threshold", b.kappa_threshold), ("threshold_1.001", 1.001 *
                                                           b.kappa_threshold)):
        c = count_entries(circles, V, delta, kappa, b.r0_m, b.theta0_rad, dt_s=1e-3)
        out[name] = {"kappa": kappa, "entries": c.entries, "final": c.final,
                     "min_range_m": c.min_range_m,
                     "entry_bearings_deg": [math.degrees(x) for x in c.entry_bearings_rad]}
    return out


def figure(path: Path, rows: list[dict], circles: Circles, V: float, delta: float,
           name: str) -> None:
    """Left: kappa* over the starts (r0, theta0) with Theta's boundary; right: kappa* against
    eta0 with the paper's threshold k V (delta^2 - eta0^2) and k V delta^2."""
    ok = [r for r in rows if r["status"] in ("bracketed", "below_min")]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.4))
    sc = ax.scatter([r["theta0_deg"] for r in ok], [r["r0_m"] for r in ok],
                    c=[r["kappa_tight"] for r in ok], cmap="viridis", s=18)
    fig.colorbar(sc, ax=ax, label="least kappa for <= 1 entry, kappa* [rad/s]")
    rr = np.linspace(circles.auxiliary_m, 2.5 * circles.desired_m, 400)
    s = 1.0 + phi(rr, circles) - delta
    keep = (s > 0) & (s < 1)
    for branch in (np.degrees(np.arcsin(s[keep])), 180 - np.degrees(np.arcsin(s[keep]))):
        ax.plot(branch, rr[keep], "k-", lw=0.8)
    worst = max(ok, key=lambda r: r["kappa_tight"])
    ax.plot(worst["theta0_deg"], worst["r0_m"], "r*", ms=12, label="worst start")
    ax.set_xlabel("theta0 [deg]")
    ax.set_ylabel("r0 [m]")
    ax.set_title(f"{name}: kappa* over the grid (line: eta0 = delta)")
    ax.legend(loc="upper right", fontsize=8)
    k = certify(circles, V, delta, 0.05, 1.5, 1.5).k
    e = np.linspace(0, delta, 200)
    bx.plot(e, k * V * (delta ** 2 - e ** 2), "C1-", label="paper: k V delta^2 e^(-2 W(0))")
    bx.axhline(k * V * delta ** 2, color="C2", ls="--", label="k V delta^2 (proof)")
    bx.scatter([r["eta0"] for r in ok], [r["kappa_tight"] for r in ok], s=10, c="C0",
               label="kappa* per start")
    bx.set_xlabel("eta0 [-]")
    bx.set_ylabel("kappa [rad/s]")
    bx.set_title("kappa* against the two constants")
    bx.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out_dir", type=Path)
    p.add_argument("--geometry", choices=sorted(GEOMETRIES), default="paper")
    p.add_argument("--r-step-m", type=float, default=0.05)
    p.add_argument("--theta-step-deg", type=float, default=5.0)
    p.add_argument("--rel-tol", type=float, default=1e-3)
    a = p.parse_args(argv)
    circles, V, delta, paper_start = GEOMETRIES[a.geometry]
    a.out_dir.mkdir(parents=True, exist_ok=True)
    started = time.time()
    starts = [("grid", s) for s in theta_grid(circles, delta, a.r_step_m,
                                              math.radians(a.theta_step_deg))]
    for fraction in BOUNDARY_FRACTIONS:
        starts += [(f"boundary_{fraction:g}", s)
                   for s in boundary_layer(circles, delta, a.r_step_m, fraction)]
    if paper_start is not None:
        starts += [("paper", paper_start), ("counterexample", COUNTEREXAMPLE)]
    brackets = []
    for layer, (r0, th0) in starts:
        b = least_single_entry_kappa(circles, V, delta, r0, th0, kappa_min=KAPPA_MIN,
                                     rel_tol=a.rel_tol)
        brackets.append((layer, b))
    rows = [row(b, layer) for layer, b in brackets]
    for r, (_, b) in zip(rows, brackets, strict=True):
        r["entries_at_threshold"] = count_entries(circles, V, delta, b.kappa_threshold, b.r0_m,
                                                  b.theta0_rad).entries
    stem = a.out_dir / f"theorem6_kappa_{a.geometry}"
    with stem.with_suffix(".csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    ok = [(r, b) for r, (_, b) in zip(rows, brackets, strict=True)
          if b.status in ("bracketed", "below_min")]
    worst_row, worst = max(ok, key=lambda x: x[1].kappa_high)
    check = {name: count_entries(circles, V, delta, kappa, worst.r0_m, worst.theta0_rad,
                                 dt_s=1e-3).entries
             for name, kappa in (("kappa_low", worst.kappa_low), ("kappa_tight", worst.kappa_high))}
    scan_starts = [(worst.r0_m, worst.theta0_rad, worst.kappa_high)]
    for layer in ("paper", "counterexample"):
        scan_starts += [(b.r0_m, b.theta0_rad, b.kappa_high) for name, b in brackets
                        if name == layer and b.status == "bracketed"]
    boundary = [b for name, b in brackets if name == "boundary_0.98" and b.status == "bracketed"]
    if boundary:
        b = boundary[len(boundary) // 2]
        scan_starts.append((b.r0_m, b.theta0_rad, b.kappa_high))
    scans = [scan(circles, V, delta, (r0, th0), ks, worst.kappa_proof)
             for r0, th0, ks in scan_starts]
    statuses = {s: sum(r["status"] == s for r in rows) for s in
                ("bracketed", "below_min", "not_final", "proof_fails")}
    above_thr = [r for r in rows if r["status"] == "bracketed" and r["ratio_to_threshold"] > 1]
    summary = {
        "geometry": a.geometry, "circles_m": [circles.desired_m, circles.auxiliary_m,
                                              circles.safety_m],
        "speed_mps": V, "delta": delta, "r_step_m": a.r_step_m,
        "theta_step_deg": a.theta_step_deg, "boundary_eta0_over_delta": BOUNDARY_FRACTIONS,
        "rel_tol": a.rel_tol, "kappa_min": KAPPA_MIN, "dt_s": 1e-2,
        "starts": len(rows), "grid_starts": sum(r["layer"] == "grid" for r in rows),
        "statuses": statuses, "kappa_proof": worst.kappa_proof,
        "kappa_tight_all": worst.kappa_high, "kappa_low_all": worst.kappa_low,
        "worst_start": {k: worst_row[k] for k in ("layer", "r0_m", "theta0_rad", "theta0_deg",
                                                  "eta0", "kappa_threshold")},
        "ratio_all_to_proof": worst.kappa_high / worst.kappa_proof,
        "worst_bracket_at_dt_1ms": check,
        "starts_needing_more_than_threshold": len(above_thr),
        "starts_with_two_entries_at_threshold": sum(
            r["entries_at_threshold"] >= 2 for r in rows),
        "max_ratio_to_threshold": max(r["ratio_to_threshold"] for r, _ in ok),
        "max_ratio_start": (lambda r: {k: r[k] for k in ("r0_m", "theta0_deg", "eta0",
                                                          "kappa_threshold", "kappa_tight")})(
            max((r for r, _ in ok), key=lambda r: r["ratio_to_threshold"])),
        "around_worst": around(circles, V, delta, worst, 10 * a.rel_tol),
        "scans": scans,
        "seconds": time.time() - started,
    }
    if paper_start is not None:
        paper_b = next(b for name, b in brackets if name == "paper")
        summary["paper_start"] = {"kappa_threshold": paper_b.kappa_threshold,
                                  "kappa_tight": paper_b.kappa_high, "status": paper_b.status,
                                  "kappa_low": paper_b.kappa_low}
    stem.with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")
    figure(stem.with_suffix(".png"), rows, circles, V, delta, a.geometry)
    brief = {k: v for k, v in summary.items() if k != "scans"}
    brief["scans"] = [{k: s[k] for k in ("r0_m", "theta0_rad", "kappa_tight", "upward_closed",
                                          "all_final")} for s in scans]
    print(json.dumps(brief, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
