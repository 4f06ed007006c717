"""The global search for the time shifts of a fit: cost profiles over a grid, no local descent.

A least-squares fit of a latency started far from the truth can stop in a local minimum (a
60 ms link fitted as 34 ms from a start at 10 ms). Before the local fit, each time shift is
therefore scanned over a whole grid with a screening model cheap enough to evaluate everywhere,
and the local fit starts from the best cell:

- **link latency L and motor time constant tau** (wheel side): the rim speed is the command
  delayed by L (applied at send + L + dt/2, as the replay does) through a first-order lag tau,
  compared with each ``E`` reading at its instant minus ``dspic.MEAN_AGE_S``; cost
  S(L, tau) = sum of squared wheel-speed errors [(m/s)^2] over readings after the first
  command + ``SETTLE_S``. Its profile along L is min over tau of S (``LINK_GRID_S`` x
  ``TAU_GRID_S``).
- **MoCap latency L_m** (pose side): the heading change over +-``WINDOW_S`` measured by the MoCap
  (frames at capture = stamp + offset - L_m) against the one the ``E`` readings integrate to,
  the scale (the unknown track and radius) fitted per L_m; profile S(L_m) over ``MOCAP_GRID_S``.

A *second minimum within the noise*: a local minimum of a profile further than ``SEPARATION_S``
from the best one whose cost exceeds the best by less than 9 S_min / G (G: the number of
``CLUSTER_S`` blocks, the independent pieces of the data; 9 = a 3-sigma change of a chi-square
with one degree of freedom). The data then do not tell the two shifts apart; the fit is run
from both and the report says so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from twin.fit.lab_run import LabRun
from twin.fit.uncertainty import CLUSTER_S
from twin.robot.dspic import MEAN_AGE_S

GRID_STEP_S = 0.001
"""Resolution of the screening model's time grid and of the latency grids [s]."""
LINK_GRID_S = np.arange(0.0, 0.3 + 1e-9, 0.002)
"""Link latencies scanned [s]: 0 to 300 ms in 2 ms."""
TAU_GRID_S = np.geomspace(0.001, 0.2, 16)
"""Motor time constants the link profile minimises over [s]: 1 to 200 ms, log-spaced."""
MOCAP_GRID_S = np.arange(0.0, 0.3 + 1e-9, 0.002)
"""MoCap latencies scanned [s]."""
SETTLE_S = 0.5
"""Readings this soon after the first command are left out of the screening cost [s]."""
WINDOW_S = 0.1
"""Half-width of the heading-change window of the MoCap screening [s]."""
SEPARATION_S = 0.01
"""Local minima closer than this to the best cell are the same minimum [s]."""


@dataclass(frozen=True)
class Profile:
    """A cost profile along one time shift: grid [s], cost [screening units], the best cell,
    and the other local minima within the noise (value [s], cost)."""

    key: str
    grid_s: tuple[float, ...]
    cost: tuple[float, ...]
    best_s: float
    threshold: float
    rivals: tuple[tuple[float, float], ...]
    note: str

    def report(self) -> dict:
        return {"grid_s": list(self.grid_s), "cost": list(self.cost), "best_s": self.best_s,
                "noise_threshold": self.threshold,
                "second_minima": [{"value_s": v, "cost": c} for v, c in self.rivals],
                "model": self.note}


def _blocks(run: LabRun) -> int:
    return max(1, int((run.end_s - float(run.command_send_s[0])) / CLUSTER_S))


def rivals(grid: np.ndarray, cost: np.ndarray, blocks: int) -> tuple[float, float,
                                                                    tuple[tuple[float, float],
                                                                          ...]]:
    """(best value, noise threshold, other local minima within it) of a profile."""
    best = int(np.nanargmin(cost))
    s_min = float(cost[best])
    threshold = 9.0 * s_min / max(1, blocks)
    found = []
    for i in range(len(grid)):
        left = cost[i - 1] if i > 0 else math.inf
        right = cost[i + 1] if i + 1 < len(grid) else math.inf
        is_min = cost[i] <= left and cost[i] <= right and (left < math.inf or right < math.inf)
        if (is_min and abs(grid[i] - grid[best]) > SEPARATION_S
                and cost[i] - s_min < threshold):
            found.append((float(grid[i]), float(cost[i])))
    merged: list[tuple[float, float]] = []
    for value, c in found:  # a flat bottom spans several cells: keep one per SEPARATION_S
        if merged and value - merged[-1][0] <= SEPARATION_S:
            if c < merged[-1][1]:
                merged[-1] = (value, c)
            continue
        merged.append((value, c))
    return float(grid[best]), threshold, tuple(merged)


def _command_grid(run: LabRun, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The time grid [s] and the commanded rim speeds sampled on it at their send times."""
    t = np.arange(float(run.command_send_s[0]) - 0.5, run.end_s + 0.5, GRID_STEP_S)
    index = np.searchsorted(run.command_send_s + 0.5 * dt, t, side="right") - 1
    ok = index >= 0
    left = np.where(ok, run.command_left_mps[np.clip(index, 0, None)], 0.0)
    right = np.where(ok, run.command_right_mps[np.clip(index, 0, None)], 0.0)
    return t, left, right


def _wheel_costs(run: LabRun, dt: float) -> np.ndarray:
    """S(tau, L) of one run over ``TAU_GRID_S`` x ``LINK_GRID_S``."""
    t, left, right = _command_grid(run, dt)
    when = run.reading_s - MEAN_AGE_S
    use = when > float(run.command_send_s[0]) + SETTLE_S
    when = when[use]
    meas = np.concatenate([run.reading_left_mps[use], run.reading_right_mps[use]])
    shifts = np.rint(LINK_GRID_S / GRID_STEP_S).astype(int)
    base = np.clip(np.rint((when - t[0]) / GRID_STEP_S).astype(int), 0, t.size - 1)
    out = np.empty((TAU_GRID_S.size, LINK_GRID_S.size))
    for i, tau in enumerate(TAU_GRID_S):
        a = math.exp(-GRID_STEP_S / tau)
        filtered = [lfilter([1.0 - a], [1.0, -a], c) for c in (left, right)]
        for j, shift in enumerate(shifts):
            at = np.clip(base - shift, 0, t.size - 1)
            pred = np.concatenate([filtered[0][at], filtered[1][at]])
            out[i, j] = float(np.sum((pred - meas) ** 2))
    return out


def wheel_profile(runs: Sequence[LabRun], dt: float) -> tuple[Profile, float]:
    """The link latency's profile over every run, and the motor time constant of the best
    cell [s]."""
    costs = sum(_wheel_costs(run, dt) for run in runs)
    profile_cost = np.min(costs, axis=0)
    best, threshold, others = rivals(LINK_GRID_S, profile_cost,
                                     sum(_blocks(r) for r in runs))
    profile = Profile("link.latency_s", tuple(float(v) for v in LINK_GRID_S),
                      tuple(float(v) for v in profile_cost), best, threshold, others,
                      "screening: first-order wheels, min over the motor time constant; "
                      "sum of squared E errors [(m/s)^2]")
    j = int(np.argmin(profile_cost))
    return profile, float(TAU_GRID_S[int(np.argmin(costs[:, j]))])


def tau_for(runs: Sequence[LabRun], dt: float, link_s: float) -> float:
    """The screening's best motor time constant at the grid cell nearest ``link_s`` [s]."""
    costs = sum(_wheel_costs(run, dt) for run in runs)
    j = int(np.argmin(np.abs(LINK_GRID_S - link_s)))
    return float(TAU_GRID_S[int(np.argmin(costs[:, j]))])


def _mocap_costs(run: LabRun) -> np.ndarray:
    """S(L_m) of one run over ``MOCAP_GRID_S`` (zeros when the run is too short)."""
    offset = float(np.median(run.frame_recv_s - run.frame_stamp_s))
    stamp = run.frame_stamp_s + offset  # capture + L_m
    yaw = np.unwrap(run.frame_yaw_rad)
    grid = np.arange(max(stamp[0], run.reading_s[0]) + 0.5,
                     min(stamp[-1], run.reading_s[-1]) - 0.5, GRID_STEP_S * 10)
    if grid.size < 10:
        return np.zeros(MOCAP_GRID_S.size)
    rate = run.reading_right_mps - run.reading_left_mps  # x 1 / track: a scale, fitted below
    when = run.reading_s - MEAN_AGE_S
    fine = np.arange(when[0], when[-1], GRID_STEP_S)
    heading = np.concatenate([[0.0], np.cumsum(np.interp(fine, when, rate)[:-1])]) * GRID_STEP_S
    e_change = (np.interp(grid + WINDOW_S, fine, heading)
                - np.interp(grid - WINDOW_S, fine, heading))
    costs = []
    for lm in MOCAP_GRID_S:
        m_change = (np.interp(grid + WINDOW_S + lm, stamp, yaw)
                    - np.interp(grid - WINDOW_S + lm, stamp, yaw))
        scale = float(e_change @ m_change) / max(float(e_change @ e_change), 1e-300)
        costs.append(float(np.sum((m_change - scale * e_change) ** 2)))
    return np.asarray(costs)


def mocap_profile(runs: Sequence[LabRun]) -> Profile:
    """The MoCap latency's profile over every run: heading changes, MoCap against the
    integrated ``E`` readings."""
    cost = sum(_mocap_costs(run) for run in runs)
    best, threshold, others = rivals(MOCAP_GRID_S, cost, sum(_blocks(r) for r in runs))
    return Profile("mocap.latency_s", tuple(float(v) for v in MOCAP_GRID_S),
                   tuple(float(v) for v in cost), best, threshold, others,
                   f"screening: MoCap heading change over +-{WINDOW_S:g} s against the E "
                   "readings' (scale fitted); sum of squares [rad^2]")
