"""One world's trace and summary from a finished ``BatchRun``, as ``TraceWriter`` fills them.

Per tick k (h = held entry of k, wd = watchdog at k):

    x, y, heading     true pose at floor(t_k / dt) steps (``KheperaPhysics.pose``)
    loop_period_s     t_k - t_(k-1) (NaN at k = 0)
    range_meas_m ...  the held estimate, eta, inside_aux and barrier flags of h
    turn_rate, wheels 0 and STOP when wd, else the held Omega and command of h
    wheel speeds      wheel joint rates x wheel radius

Range, bearing, ``eta_true`` and the flag-edge events come from ``TraceWriter.settle_filled``,
the same derivation the one-at-a-time path uses per block.
"""

from __future__ import annotations

import numpy as np

from khepera_twin.batch_law import yaw_of
from khepera_twin.batch_plan import WorldPlan, shifted
from khepera_twin.loop import RunResult
from khepera_twin.scenario import NS_PER_S
from khepera_twin.summary import summarize
from khepera_twin.trace import Trace
from khepera_twin.trace_writer import TraceWriter, column_step


def fill_trace(
    plan: WorldPlan,
    qpos: np.ndarray,
    wheel_rates: np.ndarray,
    held: dict[str, np.ndarray],
    wheel_radius_m: float,
) -> Trace:
    """The trace of one world: ``qpos`` (K, 7) free joint and ``wheel_rates`` (K, 2) [rad/s] at
    each tick's step; ``held`` holds the table's entries for each tick (already gathered)."""
    s = plan.scenario
    trace = Trace(plan.ticks)
    c = trace.columns
    x, y, yaw = qpos[:, 0], qpos[:, 1], yaw_of(qpos)
    t_s = plan.ticks_ns / NS_PER_S
    stop = plan.watchdog
    c["t_ns"][:] = plan.ticks_ns
    c["x_m"][:], c["y_m"][:], c["heading_rad"][:] = x, y, yaw
    c["range_meas_m"][:] = held["r"]
    c["range_rate_est_mps"][:] = held["rdot"]
    c["loop_period_s"][:] = t_s - shifted(t_s, np.nan)
    c["turn_rate_cmd_radps"][:] = np.where(stop, 0.0, held["omega"])
    c["wheel_left_cmd_mps"][:] = np.where(stop, 0.0, held["left_mps"])
    c["wheel_right_cmd_mps"][:] = np.where(stop, 0.0, held["right_mps"])
    c["wheel_left_mps"][:] = wheel_rates[:, 0] * wheel_radius_m
    c["wheel_right_mps"][:] = wheel_rates[:, 1] * wheel_radius_m
    c["eta"][:] = held["eta"]
    c["inside_aux"][:] = held["inside"]
    c["saturated"][:] = ~stop & held["saturated"]
    c["frame_lost"][:] = plan.lost
    c["stale"][:] = stop
    c["barrier_breach"][:] = held["breach"]
    units_left = np.where(stop, 0, held["left_units"])
    units_right = np.where(stop, 0, held["right_units"])
    step_at = column_step(c, units_left, units_right)
    TraceWriter(s, trace, ()).settle_filled(plan.ticks, step_at)
    return trace


def world_result(plan: WorldPlan, trace: Trace, wall_s: float, batch_size: int) -> RunResult:
    """The ``RunResult`` of a world that ran to its end in the batch (status ok)."""
    timing = {"wall_s": wall_s, "physics_steps": plan.final_step, "batch_size": batch_size}
    summary = summarize(
        plan.scenario, trace, status="ok", error=None, timing=timing, mocap_lost=plan.mocap_lost
    )
    return RunResult(trace, summary)
