"""How the filter's (r, rdot) misleads the law on its way into C_a (docs/ranging-finding.md).

    python scenarios/sweeps/radio_ranging_eta.py kalman 0.2 [alpha_beta 0.15 ...]

For each (estimator, noise) pair: the runs of radio_ranging_noise.toml at that grid point (its
32 starts and run seeds; the 31 starts inside Theta count), 30 s each, with their traces. Per
run:

- the lag of the rdot the law got behind the true rdot: the shift L in [0, 2] s (0.02 s steps)
  that minimises the RMS of rdot_est(t) - rdot_true(t - L) over the ticks after the first 2 s;
- the true entry into C_a (the true r falls below r_a) that precedes the first breach of r_s,
  or, in a safe run, the first: at the last tick outside, the true bearing theta, the true eta
  and the law's eta (from the filter's r and rdot; NaN where the filter's r is already below
  r_a) at that same tick, and the law's error eta_law - eta_true split into its part from rdot,
  -(sin theta_est - sin theta) with sin theta_est = sqrt(V^2 - rdot_est^2)/V, and the rest,
  phi(r_est) - phi(r), from r;
- the law's entry (its own r falls below r_a, from where it holds Omega = 0: a straight chord)
  that precedes the breach (or the first): the true r and theta there. A chord from (r, theta)
  passes the target at r sin(theta), so it breaches r_s when sin(theta) < r_s / r.

Prints markdown rows per pair: breaches (95 % Wilson interval), the median lag and the RMS at
it, and, for breached and safe runs apart, the medians at the two entries and how many runs had
true eta >= delta while the law's eta < delta at the true entry.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np

from twin.scenario import load_scenario
from twin.scenario.design import certificate_for
from twin.sim.loop import run_scenario
from twin.sweeps import expand, load_sweep
from twin.sweeps.intervals import wilson

SWEEP = Path(__file__).with_name("radio_ranging_noise.toml")


def runs_for(kind: str, noise: float) -> list:
    """The sweep's runs at one grid point (32 starts)."""
    spec = load_sweep(SWEEP)
    out = []
    for run in expand(spec):
        values = dict(run.swept)
        if values["estimator.kind"] == kind and values["ranging.noise_std_m"] == noise:
            out.append(run)
    return out


def lag_s(t: np.ndarray, est: np.ndarray, true: np.ndarray) -> tuple[float, float]:
    """(L [s], RMS [m/s]) minimising the RMS of est(t) - true(t - L), L in [0, 2] s."""
    keep = t > 2.0
    best = (np.inf, 0.0)
    for lag in np.arange(0.0, 2.0001, 0.02):
        err = est[keep] - np.interp(t[keep] - lag, t, true)
        best = min(best, (float(np.sqrt(np.mean(err * err))), float(lag)))
    return best[1], best[0]


def one_run(scenario) -> dict:
    """The lag and the entries of one run (module docstring)."""
    trace = run_scenario(scenario).trace.view()
    r_s, r_a = scenario.circles.safety_m, scenario.circles.auxiliary_m
    t, r = trace["t_s"], trace["range_m"]
    fed = np.isfinite(trace["range_rate_est_mps"])
    lag, rms = lag_s(t[fed], trace["range_rate_est_mps"][fed], trace["range_rate_true_mps"][fed])
    breach = np.flatnonzero(r < r_s)
    end = int(breach[0]) if breach.size else r.size
    law_in = trace["inside_aux"].astype(bool)
    true_in = r < r_a
    out = {"breached": bool(breach.size), "lag_s": lag, "lag_rms_mps": rms, "law": None,
           "true": None}
    law_entries = np.flatnonzero(law_in[1:end] & ~law_in[:end - 1]) + 1
    true_entries = np.flatnonzero(true_in[1:end] & ~true_in[:end - 1]) + 1
    if law_entries.size:
        e = int(law_entries[-1] if breach.size else law_entries[0])
        out["law"] = (float(np.degrees(trace["bearing_rad"][e])), float(r[e]))
    if true_entries.size:
        e = int(true_entries[-1] if breach.size else true_entries[0]) - 1  # last tick outside
        speed = scenario.robot.speed_mps
        rdot = float(np.clip(trace["range_rate_est_mps"][e], -speed, speed))
        from_rate = -(math.sqrt(speed * speed - rdot * rdot) / speed
                      - math.sin(trace["bearing_rad"][e]))
        gap = float(trace["eta"][e] - trace["eta_true"][e])
        out["true"] = (float(np.degrees(trace["bearing_rad"][e])), float(trace["eta_true"][e]),
                       float(trace["eta"][e]), from_rate, gap - from_rate)
    return out


def _entries(results: list[dict], delta: float) -> str:
    law = np.array([x["law"] for x in results if x["law"] is not None])
    true = np.array([x["true"] for x in results if x["true"] is not None])
    if not law.size or not true.size:
        return "no entry | | | | | | | | "
    m_law = np.median(law, axis=0)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all NaN: the law's r already < r_a
        m_true = np.nanmedian(true, axis=0)
    fooled = int(np.sum((true[:, 1] >= delta) & (true[:, 2] < delta)))
    inside = int(np.sum(np.isnan(true[:, 2])))
    return (f"{m_true[0]:.0f} | {m_true[1]:.2f} | {m_true[2]:.2f} ({inside} NaN) | "
            f"{m_true[3]:+.2f} | {m_true[4]:+.2f} | {fooled}/{len(true)} | "
            f"{m_law[1]:.3f} | {m_law[0]:.0f} ({law[:, 0].min():.0f}-{law[:, 0].max():.0f})")


def main(pairs: list[tuple[str, float]]) -> None:
    print("| estimator | noise [m] | breached (95 % CI) | rdot lag [s] | RMS at lag [m/s] "
          "| runs | true entry: theta [deg] | true eta | law's eta | of it from rdot | from r "
          "| true eta >= delta > law's | law's entry: true r [m] | true theta [deg] |")
    print("| --- | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: "
          "| ---: | ---: |")
    for kind, noise in pairs:
        results, delta = [], math.nan
        for run in runs_for(kind, noise):
            scenario = load_scenario(Path(run.base), dict(run.overrides))
            if certificate_for(scenario).in_theta:
                delta = scenario.controller.delta
                results.append(one_run(scenario))
        breached = [x for x in results if x["breached"]]
        safe = [x for x in results if not x["breached"]]
        head = (f"| {kind} | {noise:g} | {wilson(len(breached), len(results)).text()} | "
                f"{np.median([x['lag_s'] for x in results]):.2f} | "
                f"{np.median([x['lag_rms_mps'] for x in results]):.3f} | ")
        print(head + f"breached {len(breached)} | {_entries(breached, delta)} |")
        print("| | | | | | " + f"safe {len(safe)} | {_entries(safe, delta)} |")


if __name__ == "__main__":
    args = sys.argv[1:]
    if not args or len(args) % 2:
        sys.exit(__doc__)
    main([(args[i], float(args[i + 1])) for i in range(0, len(args), 2)])
