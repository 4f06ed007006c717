"""Synthetic runs for the recording tests: the paper's unicycle under the BLF law, in numpy.

Not a test module (no ``test_`` prefix): the recording tests import it to drive sinks through the
TraceSink API exactly as the loop does (``open``, one ``write`` per 0.5 s block, ``close``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from twin.control.circles import Circles
from twin.control.phi import phi
from twin.trace.columns import COLUMNS, Event, RunInfo, TraceBlock, TraceSink

NS_PER_S = 1_000_000_000
WHEEL_BASE_M = 0.1054
WHEEL_LIMIT_MPS = 0.8137
GEOMETRY = {
    "target_xy": [0.0, 0.0],
    "desired_m": 1.0,
    "auxiliary_m": 0.7,
    "safety_m": 0.4,
    "body_radius_m": 0.07,
    "wheel_limit_mps": WHEEL_LIMIT_MPS,
}
SCENARIO = {
    "name": "synthetic",
    "duration_s": 20.0,
    "seed": 3,
    "target": {"x_m": 0.0, "y_m": 0.0},
    "robot": {"x_m": 1.0, "y_m": 0.8, "bearing_deg": 38.0, "speed_mps": 0.6},
    "circles": {"desired_m": 1.0, "auxiliary_m": 0.7, "safety_m": 0.4},
    "controller": {"law": "blf", "delta": 0.5, "kappa": 0.015, "direction": "cw",
                   "rate_hz": 50.0},
}


def run_info(duration_s: float, name: str = "synthetic") -> RunInfo:
    scenario = dict(SCENARIO, name=name, duration_s=duration_s)
    return RunInfo(name=name, seed=3, duration_s=duration_s, scenario=scenario,
                   geometry=dict(GEOMETRY), recording_id=f"{name}-test")


def law_run_info(duration_s: float, law_names: tuple[str, ...],
                 name: str = "synthetic") -> RunInfo:
    """A RunInfo whose law has the diagnostics ``law_names`` (trace columns ``law_<name>``)."""
    return dataclasses.replace(run_info(duration_s, name), law_columns=tuple(law_names))


def _eta(r: float, theta: float, r_d: float, r_a: float, k: float) -> float:
    """eta = 1 - sin(theta) + phi(r) (``twin.control.phi``, the one phi), r >= r_a."""
    return 1.0 - math.sin(theta) + phi(r, Circles(r_d, r_a, 0.5 * r_a))


def synthetic_columns(
    duration_s: float, rate_hz: float = 50.0, seed: int = 3
) -> dict[str, np.ndarray]:
    """Trace columns of the ideal unicycle under the BLF law (kappa = 0.015, V = 0.6 m/s)."""
    rng = np.random.default_rng(seed)
    r_d, r_a, delta, kappa, v = 1.0, 0.7, 0.5, 0.015, 0.6
    k = 1.0 / math.sqrt(r_d**2 - r_a**2)
    n = round(duration_s * rate_hz)
    period_ns = round(NS_PER_S / rate_hz)
    cols = {c.name: np.zeros(n, dtype=c.dtype) for c in COLUMNS}
    x, y = 1.0, 0.8
    psi = math.radians(38.0) + math.atan2(-y, -x)
    omega, last_r = 0.0, math.hypot(x, y)
    dt = 1.0 / rate_hz
    for i in range(n):
        r = math.hypot(x, y)
        theta = (psi - math.atan2(-y, -x)) % (2 * math.pi)
        inside = r < r_a
        eta = math.nan if inside else _eta(r, theta, r_d, r_a, k)
        if not inside:
            omega = (v / r) * (1 - math.sin(theta)) - k * v * math.sqrt(r * r - r_a * r_a) / r
            omega += kappa * math.cos(theta) / (delta**2 - eta**2)
        else:
            omega = 0.0
        left, right = v - omega * WHEEL_BASE_M / 2, v + omega * WHEEL_BASE_M / 2
        sat = max(abs(left), abs(right)) > WHEEL_LIMIT_MPS
        row = {
            "t_ns": i * period_ns, "t_s": i * dt, "x_m": x, "y_m": y,
            "heading_rad": psi % (2 * math.pi), "range_m": r, "bearing_rad": theta,
            "range_meas_m": r + rng.normal(0, 3e-4), "range_rate_est_mps": (r - last_r) / dt,
            "loop_period_s": dt, "turn_rate_cmd_radps": omega,
            "wheel_left_cmd_mps": float(np.clip(left, -WHEEL_LIMIT_MPS, WHEEL_LIMIT_MPS)),
            "wheel_right_cmd_mps": float(np.clip(right, -WHEEL_LIMIT_MPS, WHEEL_LIMIT_MPS)),
            "eta": 0.0 if inside else eta, "eta_true": eta, "inside_aux": inside,
            "saturated": sat, "barrier_breach": (not inside) and eta >= delta,
        }
        for name, value in row.items():
            cols[name][i] = value
        if rng.random() < 0.01:
            cols["range_meas_m"][i] = math.nan
            cols["frame_lost"][i] = True
        last_r = r
        for _ in range(10):  # substeps of the kinematics
            x += v * math.cos(psi) * dt / 10
            y += v * math.sin(psi) * dt / 10
            psi += omega * dt / 10
    cols["wheel_left_mps"][1:] = cols["wheel_left_cmd_mps"][:-1]
    cols["wheel_right_mps"][1:] = cols["wheel_right_cmd_mps"][:-1]
    return cols


def synthetic_events(cols: dict[str, np.ndarray], r_a: float = 0.7) -> list[Event]:
    """aux_entry / aux_exit at the ticks where the true range crosses r_a."""
    inside = cols["range_m"] < r_a
    events = []
    for i in np.flatnonzero(inside[1:] != inside[:-1]) + 1:
        kind = "aux_entry" if inside[i] else "aux_exit"
        events.append(Event(int(cols["t_ns"][i]), kind, f"{kind} at r = {cols['range_m'][i]:.4f} m",
                            {"range_m": float(cols["range_m"][i])}))
    return events


def blocks(cols: dict[str, np.ndarray], events: Sequence[Event], block_s: float = 0.5,
           stop: int | None = None) -> list[TraceBlock]:
    """The loop's cadence: a block once a tick reaches the next flush time."""
    n = len(cols["t_ns"]) if stop is None else stop
    out, start, start_ns, next_ns = [], 0, 0, round(block_s * NS_PER_S)
    for i in range(n):
        t = int(cols["t_ns"][i])
        if t >= next_ns or i == n - 1:
            end_ns = t + 1
            view = {k: v[start:i + 1] for k, v in cols.items()}
            evs = tuple(e for e in events if start_ns <= e.t_ns < end_ns)
            out.append(TraceBlock(start, i + 1, view, evs))
            start, start_ns, next_ns = i + 1, end_ns, end_ns - 1 + round(block_s * NS_PER_S)
    return out


def summary_for(cols: dict[str, np.ndarray], n: int, status: str = "ok",
                error: str | None = None) -> dict[str, Any]:
    return {"scenario": "synthetic", "status": status, "error": error, "ticks": n,
            "duration_s": float(cols["t_s"][n - 1]) if n else 0.0,
            "min_range_m": float(cols["range_m"][:n].min()) if n else None}


def drive(sinks: Sequence[TraceSink], duration_s: float, *, fail_at_s: float | None = None,
          name: str = "synthetic") -> tuple[dict[str, np.ndarray], list[Event], dict[str, Any]]:
    """Run a synthetic trace through ``sinks``; with ``fail_at_s`` the run stops there with an
    ``error`` event and ``status: error``, as the loop does. Returns (columns, events, summary)
    for the rows actually written."""
    cols = synthetic_columns(duration_s)
    events = synthetic_events(cols)
    stop, status, error = None, "ok", None
    if fail_at_s is not None:
        stop = int(np.searchsorted(cols["t_s"], fail_at_s))
        t_fail = int(cols["t_ns"][stop - 1])
        events = [e for e in events if e.t_ns <= t_fail]
        error = "SimulationDivergedError: synthetic failure"
        events.append(Event(t_fail, "error", error, {}))
        status = "error"
    info = run_info(duration_s, name)
    for sink in sinks:
        sink.open(info)
    for block in blocks(cols, events, stop=stop):
        for sink in sinks:
            sink.write(block)
    n = len(cols["t_ns"]) if stop is None else stop
    summary = summary_for(cols, n, status, error)
    for sink in sinks:
        sink.close(summary)
    written = {k: v[:n] for k, v in cols.items()}
    return written, events, summary


def distinct_colours(image: np.ndarray) -> int:
    """The number of distinct RGB triples of an 8-bit picture (``imread``'s values k/255, k an
    integer, or the integers 0-255 themselves): ``len(np.unique(rgb.reshape(-1, 3), axis=0))``,
    counted on one integer per pixel (``r << 16 | g << 8 | b``), which sorts some 50 times
    faster than rows of floats (42 s against 0.6 s for the three plots of a run, loaded).

    A picture that is not 8-bit (a value off the k/255 grid by more than 1e-6) is refused with
    an ``AssertionError`` rather than counted coarser."""
    rgb = np.asarray(image)[..., :3]
    levels = rgb * 255.0 if rgb.dtype.kind == "f" else rgb.astype(np.float64)
    k = np.rint(levels).astype(np.uint32)
    assert np.max(np.abs(levels - k)) < 1e-6 * 255, "not an 8-bit picture"
    return int(np.unique((k[..., 0] << 16) | (k[..., 1] << 8) | k[..., 2]).size)
