"""Bounds on every scenario value that sets time, memory or work, checked before work starts.

The cost of a run is estimated by arithmetic, never by allocating:

- physics steps  N_step  = duration_s / physics.timestep_s   (CPU: about ``STEP_COST_S`` each);
- MoCap frames   N_frame = duration_s * (mocap.rate_hz + ranging.rate_hz) + 2 (radio readings
  count as frames);
- control ticks  N_tick  = duration_s * controller.rate_hz;
- memory         M = ``BYTES_PER_SAMPLE`` * (N_frame + N_tick) (the precomputed frame and tick
  arrays: noise, dropouts, capture and arrival times, jittered deadlines).

A fleet of N robots (``check_fleet_cost``) counts N x N_step robot-steps and every robot's
frames and ticks, at most ``MAX_ROBOTS`` robots.

A value over its limit is ``BudgetError(key, value, rule)`` (a ``ScenarioError``: exit 2).

Every other number that reaches arithmetic has a range too (``MAGNITUDES``, ``check_magnitudes``):
finite is not enough, since 1e300 squared is infinity and a rate of 1e-10 Hz is a period of
1e19 ns, beyond the int64 nanosecond clock. The ranges are wide (metres to kilometres, a rate
down to one reading per 100 s) so that no meaningful scenario is refused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from twin.errors import BudgetError

MAX_DURATION_S = 86_400.0
"""Longest run: one day [s] (the paper's runs are 150 s; a lab session is minutes)."""
MIN_TIMESTEP_S = 1e-6
"""Shortest physics step [s]: the schedule works on a nanosecond grid, and MuJoCo below 1 us is
only round-off."""
MAX_RATE_HZ = 10_000.0
"""Fastest MoCap (and so controller) rate [Hz]: above any Qualisys camera's full-frame rate."""
MAX_LATENCY_S = 10.0
"""Longest MoCap or command-link latency [s] (a real one is milliseconds)."""
MAX_HOLD_S = 60.0
"""Longest stale-frame threshold and dropout burst [s]."""
MAX_BLACKOUTS = 10_000
"""Most entries in ``mocap.blackouts_s``."""
MAX_PHYSICS_STEPS = 200_000_000
"""Most physics steps in one run (about 50 min of CPU at ``STEP_COST_S``)."""
STEP_COST_S = 15e-6
"""Measured CPU time of one step of the Python loop [s] (1.15 s for the 75 000 steps of the
150 s paper run), used only to say how long a refused run would have taken."""
BYTES_PER_SAMPLE = 96
"""Memory per MoCap frame or control tick held in the precomputed arrays [bytes] (12 float64)."""
MAX_MEMORY_BYTES = 2_000_000_000
"""Most memory the precomputed arrays of one run may take [bytes]."""
MIN_RATE_HZ = 0.01
"""Slowest MoCap, controller or radio rate [Hz]: a period of 100 s (a slower one leaves the run's
nanosecond clock, int64, at 1e-10 Hz)."""
MAX_POSITION_M = 1000.0
"""Largest coordinate, range or radius [m] (the lab's arena is 2.5 m; squares stay finite)."""
MAX_NOISE_M = 100.0
"""Largest noise, bias or outlier size of a position or range [m]."""
MAX_ANGLE_DEG = 3600.0
"""Largest angle a user types [deg] (ten turns)."""
MIN_SPEED_MPS = 1e-3
"""Slowest forward speed [m/s]: the tuning rules divide by V^2 / r_d."""
MAGNITUDES: dict[str, tuple[float, float, str]] = {
    "target.x_m": (-MAX_POSITION_M, MAX_POSITION_M, "m"),
    "target.y_m": (-MAX_POSITION_M, MAX_POSITION_M, "m"),
    "robot.x_m": (-MAX_POSITION_M, MAX_POSITION_M, "m"),
    "robot.y_m": (-MAX_POSITION_M, MAX_POSITION_M, "m"),
    "robot.range_m": (0.0, MAX_POSITION_M, "m"),
    "robot.angle_deg": (-MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg"),
    "robot.bearing_deg": (-MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg"),
    "robot.heading_deg": (-MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg"),
    "robot.speed_mps": (MIN_SPEED_MPS, math.inf, "m/s"),
    "circles.desired_m": (0.0, MAX_POSITION_M, "m"),
    "circles.auxiliary_m": (0.0, MAX_POSITION_M, "m"),
    "circles.safety_m": (0.0, MAX_POSITION_M, "m"),
    "controller.rate_hz": (MIN_RATE_HZ, math.inf, "Hz"),
    "controller.delta": (1e-6, 100.0, ""),
    "controller.kappa": (1e-9, 1e3, ""),
    "mocap.rate_hz": (MIN_RATE_HZ, math.inf, "Hz"),
    "mocap.position_noise_m": (0.0, MAX_NOISE_M, "m"),
    "mocap.yaw_noise_deg": (0.0, 360.0, "deg"),
    "ranging.rate_hz": (MIN_RATE_HZ, math.inf, "Hz"),
    "ranging.noise_std_m": (0.0, MAX_NOISE_M, "m"),
    "ranging.bias_m": (-MAX_NOISE_M, MAX_NOISE_M, "m"),
    "ranging.outlier_mean_m": (0.0, MAX_NOISE_M, "m"),
    "ranging.stale_after_s": (0.0, MAX_DURATION_S, "s"),  # 100 s: "never" in the sweeps
    "estimator.noise_std_m": (1e-6, MAX_NOISE_M, "m"),
    "estimator.accel_std_mps2": (1e-6, 1e3, "m/s^2"),
    "estimator.window_s": (0.0, MAX_HOLD_S, "s"),
    "estimator.gate_sigma": (0.0, 1e3, ""),
    "lab.arena_radius_m": (0.0, MAX_POSITION_M, "m"),
    "lab.geofence_margin_m": (0.0, MAX_POSITION_M, "m"),
    "summary.final_window_s": (0.0, MAX_DURATION_S, "s"),
    "summary.converged_range_tol_m": (0.0, MAX_POSITION_M, "m"),
    "summary.converged_bearing_tol_deg": (0.0, 360.0, "deg"),
}
"""Inclusive [low, high] of each number that reaches arithmetic and has no tighter rule of its
own (the sign rules, e.g. > 0, stay where the section is checked)."""
MAX_NAME_CHARS = 120
"""Longest scenario or sweep name [characters] (it becomes a folder name with a time stamp)."""
MAX_ROBOTS = 8
"""Most robots in one fleet (``[[robots]]``, ``fleet.count``): every robot adds its bodies and
contacts to the one MuJoCo model and its own controller loop, MoCap body and random streams to
the one Python loop, so a run costs about N times one robot's, and the pair block grows as
N (N - 1) / 2 (28 pairs at 8)."""
MAX_ROBOT_NAME_CHARS = 64
"""Longest robot name [characters] (a QTM body, an MJCF prefix, a folder and an entity path)."""
FLEET_MAGNITUDES: dict[str, tuple[float, float, str]] = {
    "fleet.contact_distance_m": (0.0, MAX_POSITION_M, "m"),
    "fleet.range_m": (0.0, MAX_POSITION_M, "m"),
    "fleet.angle_deg": (-MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg"),
    "fleet.spacing_deg": (-MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg"),
    "fleet.bearing_deg": (-MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg"),
    "fleet.heading_deg": (-MAX_ANGLE_DEG, MAX_ANGLE_DEG, "deg"),
}
"""The ranges of ``[fleet]``'s numbers, as ``MAGNITUDES`` (``check_magnitudes(..., ranges=)``)."""


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.3g} h" if seconds >= 3600 else f"{seconds:.3g} s"


def check_cost(top: Mapping[str, Any], sections: Mapping[str, Mapping[str, Any]]) -> None:
    """Refuse a run whose steps or memory exceed the budget (after the per-key limits)."""
    duration = top["duration_s"]
    timestep = sections["physics"]["timestep_s"]
    steps = duration / timestep
    if steps > MAX_PHYSICS_STEPS:
        rule = (f"duration_s / physics.timestep_s = {duration:g} / {timestep:g} = {steps:.3g} "
                f"physics steps (about {_hours(steps * STEP_COST_S)} of CPU); the limit is "
                f"{MAX_PHYSICS_STEPS:.3g} steps per run")
        raise BudgetError("physics.timestep_s", timestep, rule)
    frames = duration * (sections["mocap"]["rate_hz"] + (sections["ranging"].get("rate_hz") or 0.0))
    frames += 2
    ticks = duration * sections["controller"]["rate_hz"]
    memory = BYTES_PER_SAMPLE * (frames + ticks)
    if memory > MAX_MEMORY_BYTES:
        rule = (f"duration_s x (mocap.rate_hz + controller.rate_hz) = {frames + ticks:.3g} frames "
                f"and ticks, about {memory / 1e9:.3g} GB; the limit is "
                f"{MAX_MEMORY_BYTES / 1e9:g} GB per run")
        raise BudgetError("duration_s", duration, rule)


def check_fleet_cost(duration_s: float, timestep_s: float,
                     rates_hz: Sequence[tuple[float, float, float]]) -> None:
    """Refuse a fleet whose work or memory exceeds the one-run budget, each robot counted.

    ``rates_hz``: per robot (MoCap, radio or 0, controller) [Hz]. Work: N x duration_s /
    physics.timestep_s robot-steps against ``MAX_PHYSICS_STEPS`` (an estimate: each robot's share
    of a step taken as one robot's ``STEP_COST_S``); memory: ``BYTES_PER_SAMPLE`` x the sum over
    robots of duration_s x (MoCap + radio + controller rate) + 2 (each robot's own frame and tick
    arrays) against ``MAX_MEMORY_BYTES``. ``BudgetError`` as ``check_cost``.
    """
    count = len(rates_hz)
    steps = count * duration_s / timestep_s
    if steps > MAX_PHYSICS_STEPS:
        rule = (f"{count} robots x duration_s / physics.timestep_s = {count} x {duration_s:g} / "
                f"{timestep_s:g} = {steps:.3g} robot-steps (about {_hours(steps * STEP_COST_S)} "
                f"of CPU); the limit is {MAX_PHYSICS_STEPS:.3g} per run")
        raise BudgetError("physics.timestep_s", timestep_s, rule)
    samples = sum(duration_s * (mocap + radio + control) + 2 for mocap, radio, control in rates_hz)
    memory = BYTES_PER_SAMPLE * samples
    if memory > MAX_MEMORY_BYTES:
        rule = (f"{count} robots' frames and ticks, duration_s x (mocap.rate_hz + "
                f"controller.rate_hz) each = {samples:.3g}, about {memory / 1e9:.3g} GB; the limit "
                f"is {MAX_MEMORY_BYTES / 1e9:g} GB per run")
        raise BudgetError("duration_s", duration_s, rule)


def check_magnitudes(sections: Mapping[str, Mapping[str, Any]],
                     ranges: Mapping[str, tuple[float, float, str]] = MAGNITUDES) -> None:
    """Every number of ``ranges`` (``MAGNITUDES``) within its range (a key not given, None, is
    not checked; zero or a negative value where the range starts at or above 0 is left to the
    section's sign rule). ``BudgetError(key, value, "must be in [low, high] unit")``."""
    for dotted, (low, high, unit) in ranges.items():
        name, _, key = dotted.partition(".")
        value = sections.get(name, {}).get(key)
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        if value <= 0 <= low:
            continue  # the section's own sign rule (> 0, >= 0) says it more plainly
        if not low <= value <= high:
            shown = f"{low:g}, {high:g}] {unit}".rstrip() if math.isfinite(high) else None
            rule = f"must be in [{shown}" if shown else f"must be >= {low:g} {unit}".rstrip()
            if dotted.endswith("rate_hz"):
                rule += f" (a period of at most {1 / low:g} s)"
            raise BudgetError(dotted, value, rule)


def check_limits(top: Mapping[str, Any], sections: Mapping[str, Mapping[str, Any]]) -> None:
    """Per-key limits on the values that set time or memory (types already checked)."""
    if top["duration_s"] > MAX_DURATION_S:
        raise BudgetError("duration_s", top["duration_s"],
                          f"must be <= {MAX_DURATION_S:g} s (one day)")
    timestep = sections["physics"]["timestep_s"]
    if 0 < timestep < MIN_TIMESTEP_S:
        raise BudgetError("physics.timestep_s", timestep,
                          f"must be >= {MIN_TIMESTEP_S:g} s (the schedule's grid is 1 ns)")
    for dotted in ("mocap.rate_hz", "controller.rate_hz", "ranging.rate_hz"):
        name, key = dotted.split(".")
        if (sections[name].get(key) or 0.0) > MAX_RATE_HZ:
            raise BudgetError(dotted, sections[name][key], f"must be <= {MAX_RATE_HZ:g} Hz")
    for dotted in ("mocap.latency_s", "link.latency_s", "ranging.latency_s"):
        name, key = dotted.split(".")
        if (sections[name].get(key) or 0.0) > MAX_LATENCY_S:
            raise BudgetError(dotted, sections[name][key], f"must be <= {MAX_LATENCY_S:g} s")
    for dotted in ("controller.stale_after_s", "mocap.dropout_burst_s"):
        name, key = dotted.split(".")
        if sections[name][key] > MAX_HOLD_S:
            raise BudgetError(dotted, sections[name][key], f"must be <= {MAX_HOLD_S:g} s")
    blackouts = sections["mocap"]["blackouts_s"]
    if len(blackouts) > MAX_BLACKOUTS:
        raise BudgetError("mocap.blackouts_s", f"{len(blackouts)} entries",
                          f"must hold at most {MAX_BLACKOUTS} intervals")
    if len(top["name"]) > MAX_NAME_CHARS:
        raise BudgetError("name", top["name"], f"must be at most {MAX_NAME_CHARS} characters")
