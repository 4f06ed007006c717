"""The summary of a run (``summary.json``), computed from the trace alone.

Closest approach and circle entries are taken over the straight segments between consecutive
controller ticks (the robot moves 1.2 cm per tick at 0.6 m/s and straight inside C_a), so a
graze of the auxiliary or safety circle between two ticks is not missed.

Everything is relative to H as it moves (the trace's ``target_x_m``, ``target_y_m``):
``min_range_m`` is the closest approach to the moving H, ``final_range_m`` the mean range about
it over the final window; ``target`` describes the target's own motion.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twin.errors import LawError
from twin.law.binding import law_summary, scenario_law_summary
from twin.law.bound import BoundLaw
from twin.robot.hardware import BODY_RADIUS_M
from twin.scenario import Scenario
from twin.scenario.design import law_certificate
from twin.scenario.expectations import evaluate
from twin.scenario.target_motion import path_stats, target_path
from twin.trace.columns import Trace


def segment_distances(x: np.ndarray, y: np.ndarray, hx: float, hy: float) -> np.ndarray:
    """Smallest distance from H to each segment p_i -> p_{i+1} [m] (length n - 1)."""
    px, py = x[:-1] - hx, y[:-1] - hy
    dx, dy = np.diff(x), np.diff(y)
    length2 = dx * dx + dy * dy
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(length2 > 0, -(px * dx + py * dy) / length2, 0.0)
    s = np.clip(s, 0.0, 1.0)
    return np.hypot(px + s * dx, py + s * dy)


def count_entries(start_inside: bool, segment_inside: np.ndarray) -> int:
    """Rising edges of 'inside' over the segments, the start state counting as the first."""
    states = np.concatenate(([start_inside], segment_inside))
    return int(np.count_nonzero(states[1:] & ~states[:-1]))


def rising_edges(flags: np.ndarray) -> int:
    flags = np.asarray(flags, dtype=bool)
    return int(np.count_nonzero(flags[1:] & ~flags[:-1]) + (1 if flags.size and flags[0] else 0))


def converged_at(t: np.ndarray, ok: np.ndarray) -> float | None:
    """First time after which ``ok`` holds at every remaining tick (None if it fails at the end)."""
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[bad[-1] + 1]) if bad.size else float(t[0])


def _mean(values: np.ndarray) -> float | None:
    return float(np.mean(values)) if values.size else None


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def trace_metrics(scenario: Scenario, columns: dict[str, np.ndarray]) -> dict[str, Any]:
    """Closest approach, entries, convergence and wheel figures of a trace (rows of one run)."""
    t = columns["t_s"]
    r, bearing = columns["range_m"], columns["bearing_rad"]
    c = scenario.circles
    n = t.size
    if n == 0:
        return {"min_range_m": None, "aux_entries": 0, "safety_breaches": 0}
    seg = _relative_segments(scenario, columns) if n > 1 else np.empty(0)
    min_range = float(min(r.min(), seg.min())) if seg.size else float(r.min())
    goal = math.pi / 2 if scenario.controller.direction == "cw" else 3 * math.pi / 2
    ok = (np.abs(r - c.desired_m) <= scenario.summary.converged_range_tol_m) & (
        np.abs(bearing - goal) <= scenario.summary.converged_bearing_tol_rad
    )
    window = t >= t[-1] - scenario.summary.final_window_s
    wheels = np.abs(np.concatenate((columns["wheel_left_mps"], columns["wheel_right_mps"])))
    cmds = np.abs(np.concatenate((columns["wheel_left_cmd_mps"], columns["wheel_right_cmd_mps"])))
    at = converged_at(t, ok)
    return {
        "min_range_m": min_range,
        "min_hull_range_m": min_range - BODY_RADIUS_M,
        "aux_entries": count_entries(bool(r[0] < c.auxiliary_m), seg < c.auxiliary_m),
        "safety_breaches": count_entries(bool(r[0] < c.safety_m), seg < c.safety_m),
        "final_range_m": _mean(r[window]),
        "final_bearing_deg": _mean(np.degrees(bearing[window])),
        "final_turn_rate_radps": _mean(columns["turn_rate_cmd_radps"][window]),
        "max_wheel_speed_mps": float(wheels.max()),
        "max_wheel_cmd_mps": float(cmds.max()),
        "saturated_fraction": float(np.mean(columns["saturated"])),
        "converged_at_s": at,
        "converged": at is not None,
        "barrier_breaches": rising_edges(columns["barrier_breach"]),
        "watchdog_stops": rising_edges(columns["stale"]),
    }


def _relative_segments(scenario: Scenario, columns: dict[str, np.ndarray]) -> np.ndarray:
    """Closest approach over each inter-tick segment of the robot's path relative to H [m]:
    p_i - H_i -> p_{i+1} - H_{i+1} about the origin (H linear between ticks too); for a still
    target the segments of p about the scenario's H, float for float as before."""
    x, y = columns["x_m"], columns["y_m"]
    if not target_path(scenario).moving:
        return segment_distances(x, y, scenario.target.x_m, scenario.target.y_m)
    return segment_distances(x - columns["target_x_m"], y - columns["target_y_m"], 0.0, 0.0)


def target_metrics(scenario: Scenario) -> dict[str, Any]:
    """The target's own motion over the run: kind, largest speed [m/s], path length [m]
    (of ``target_path``, whatever the trace covered)."""
    path = target_path(scenario)
    speed, length = path_stats(path)
    return {"motion": scenario.target.motion, "moving": path.moving, "max_speed_mps": speed,
            "path_length_m": length, "max_speed_fraction_of_v": speed / scenario.robot.speed_mps,
            "final_xy_m": list(path.position(scenario.duration_s))}


def loop_timing(columns: dict[str, np.ndarray]) -> dict[str, float | None]:
    periods = columns["loop_period_s"][1:]
    if not periods.size:
        return {"loop_period_mean_s": None, "loop_period_std_s": None, "loop_period_max_s": None}
    return {
        "loop_period_mean_s": float(periods.mean()),
        "loop_period_std_s": float(periods.std()),
        "loop_period_max_s": float(periods.max()),
    }


def _rms(values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values * values))) if values.size else None


def estimation_errors(columns: dict[str, np.ndarray]) -> dict[str, float | None]:
    """RMS of the range reading minus the true range at the tick [m] and of the range-rate
    estimate minus the true range-rate [m/s], over the ticks where both are defined (a reading's
    age, from its capture to the tick, counts in the range error)."""
    return {
        "range_error_rms_m": _rms(columns["range_meas_m"] - columns["range_m"]),
        "range_rate_error_rms_mps": _rms(
            columns["range_rate_est_mps"] - columns["range_rate_true_mps"]
        ),
    }


def summarize(
    scenario: Scenario,
    trace: Trace,
    *,
    status: str,
    error: str | None,
    timing: dict[str, Any],
    mocap_lost: int = 0,
    certificate: dict[str, Any] | None = None,
    law: BoundLaw | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` dict of a run; ``expectations`` evaluated against it. Its ``law``
    names the law that ran and its params, from ``law`` itself (the controller's bound law;
    None: the scenario's, for a run that ended before one was built); ``certificate`` is the
    law's (None: its module offers none)."""

    columns = trace.view()
    metrics = trace_metrics(scenario, columns)
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "duration_s": float(columns["t_s"][-1]) if trace.n else 0.0,
        "planned_duration_s": scenario.duration_s,
        "ticks": trace.n,
        **metrics,
        "safe": status == "ok"
        and metrics["min_range_m"] is not None
        and metrics["min_range_m"] >= scenario.circles.safety_m,
        "stale_frames": _stale_ticks(columns),
        "mocap_frames_lost": mocap_lost,
        **loop_timing(columns),
        **estimation_errors(columns),
        "law": law_summary(law) if law is not None else scenario_law_summary(scenario),
        "certificate": certificate if certificate is not None else _certificate(scenario),
        "status": status,
        "error": error,
        "events": _event_counts(trace),
        "target": target_metrics(scenario),
        "timing": timing,
    }
    for key in ("final_range_m", "final_bearing_deg", "final_turn_rate_radps"):
        summary[key] = _finite(summary.get(key))
    summary["expectations"] = evaluate(scenario.expect, summary)
    return summary


def _certificate(scenario: Scenario) -> dict[str, Any] | None:
    try:
        return law_certificate(scenario)
    except LawError as error:  # a user's certify that fails must not lose the run's summary
        return {"certified": False, "error": str(error)}


def _stale_ticks(columns: dict[str, np.ndarray]) -> int:
    """Controller ticks whose newest MoCap frame was lost (the previous command was held)."""
    return int(np.count_nonzero(columns["frame_lost"]))


def _event_counts(trace: Trace) -> dict[str, int]:
    counts: dict[str, int] = {}
    for event in trace.events:
        counts[event.kind] = counts.get(event.kind, 0) + 1
    return counts
