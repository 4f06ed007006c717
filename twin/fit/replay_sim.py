"""Open-loop replay of a lab run's commands in the twin, restarted from the measured state.

For horizon H, segment j starts at s_j = s_0 + j H (s_0: the first instant with a frame and an
``E`` reading on both sides). At s_j the MuJoCo robot is reset to the MoCap pose at s_j (a
quadratic least-squares fit through the frames within 0.1 s, against their noise), rolling at
the ``E`` speeds interpolated at s_j, its set-points those of the last command in effect; then
the recorded commands take effect at send + ``link.latency_s`` + dt / 2 (the mean rounding of
the twin's own command link to its physics step), exactly (a shortened physics
step ends on each event, so every prediction is a continuous function of the latencies), and
the model is sampled at each frame's capture instant (``LabRun.capture_s(mocap.latency_s)``)
and ``dspic.MEAN_AGE_S`` (10 ms) before each ``E`` reading's instant, up to s_j + H.
Predicted wheel speeds are encoder rim speeds (joint rate x nominal radius), as ``E`` reports:
the dsPic's ``E`` is the mean speed over a 10 ms window whose centre is on average 10 ms old
(``twin.robot.dspic``), which the rim speed at that age matches to second order.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from twin.fit.lab_run import LabRun
from twin.robot.dspic import MEAN_AGE_S
from twin.robot.physics import KheperaPhysics
from twin.scenario import Scenario

MAX_INTERPOLATION_GAP_S = 0.05
"""A restart needs frames and readings no further apart than this around s_j [s]."""
_EPS_S = 1e-9


class Predictions(NamedTuple):
    """The replay's predictions and the measurements they face, one row per sample.

    frame_*: at frame capture instants: ``since`` (time since the segment's restart [s]),
      predicted and measured x, y [m], yaw [rad]; reading_*: at ``E`` instants: predicted and
      measured encoder rim speeds [m/s]; segments: restart instants s_j [s].
    """

    frame_since_s: np.ndarray
    x_pred: np.ndarray
    y_pred: np.ndarray
    yaw_pred: np.ndarray
    x_meas: np.ndarray
    y_meas: np.ndarray
    yaw_meas: np.ndarray
    reading_since_s: np.ndarray
    left_pred: np.ndarray
    right_pred: np.ndarray
    left_meas: np.ndarray
    right_meas: np.ndarray
    segments: np.ndarray


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angle wrapped to (-pi, pi] [rad]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def _interp(t: float, times: np.ndarray, values: np.ndarray) -> float | None:
    """Linear interpolation at t, or None without samples within the gap on both sides."""
    i = int(np.searchsorted(times, t))
    if i == 0 or i >= times.size:
        return None
    if times[i] - t > MAX_INTERPOLATION_GAP_S or t - times[i - 1] > MAX_INTERPOLATION_GAP_S:
        return None
    w = (t - times[i - 1]) / (times[i] - times[i - 1])
    return float(values[i - 1] + w * (values[i] - values[i - 1]))


SMOOTH_S = 0.1
"""Half-width of the window of frames a restart pose is estimated from [s]."""


def _smoothed(t: float, times: np.ndarray, values: np.ndarray) -> float:
    """Value at t of a least-squares quadratic through the samples within +-SMOOTH_S of t
    (the restart pose: one frame's MoCap noise in the heading would grow into a position error
    of v H times it); linear interpolation where fewer than 5 samples are in the window."""
    a, b = np.searchsorted(times, (t - SMOOTH_S, t + SMOOTH_S))
    if b - a < 5:
        return float(np.interp(t, times, values))
    u = times[a:b] - t
    coefficients = np.polyfit(u, values[a:b], 2)
    return float(coefficients[-1])


def _advance(physics: KheperaPhysics, duration_s: float, dt: float) -> None:
    """Step ``duration_s`` [s]: whole steps of dt, then one shortened step for the rest."""
    n = int(duration_s / dt + _EPS_S)
    if n > 0:
        physics.step(n)
    rest = duration_s - n * dt
    if rest > _EPS_S:
        physics.model.opt.timestep = rest
        try:
            physics.step(1)
        finally:
            physics.model.opt.timestep = dt


def segment_starts(run: LabRun, capture_s: np.ndarray, horizon_s: float) -> np.ndarray:
    """Restart instants s_j = s_0 + j H whose whole segment has data [s]."""
    start = max(float(capture_s[0]), float(run.reading_s[0]),
                float(run.command_send_s[0])) + MAX_INTERPOLATION_GAP_S
    end = min(float(capture_s[-1]), float(run.reading_s[-1]), run.end_s)
    count = int((end - start) / horizon_s + _EPS_S)
    return start + horizon_s * np.arange(count)


class Plan(NamedTuple):
    """Which samples a replay compares: restart instants [s] and, per segment, the frame and
    reading indices. Fixed once (``make_plan``) so a fit compares the same samples at every
    trial of the latencies."""

    starts: tuple[float, ...]
    frames: tuple[np.ndarray, ...]
    readings: tuple[np.ndarray, ...]


STALL_RTT_S = 0.02
STALL_GAP_S = 0.05
"""A segment is left out of a plan when an ``E`` round trip in it took STALL_RTT_S longer than
the run's median, or frames stopped arriving for STALL_GAP_S [s]: a stalled link or robot
delays the commands by an unknown time, which no parameter of the twin explains."""

SAMPLE_MARGIN_S = 0.05
"""Samples closer than this to a restart are left out of a plan (so a latency change of up
to this much never moves a sample before its restart; a larger one takes it at the restart,
``_events``) [s]."""


def _window(times: np.ndarray, start: float, horizon_s: float) -> np.ndarray:
    return np.flatnonzero((times > start + SAMPLE_MARGIN_S) & (times <= start + horizon_s))


def make_plan(run: LabRun, scenario: Scenario, horizon_s: float) -> Plan:
    """The segments with a measured state at their restart, and their samples."""
    capture = run.capture_s(scenario.mocap.latency_s)
    yaw = np.unwrap(run.frame_yaw_rad)
    starts, frames, readings = [], [], []
    slow = run.reading_rtt_s > np.median(run.reading_rtt_s) + STALL_RTT_S
    stalls = np.concatenate([run.reading_s[slow],
                             run.frame_recv_s[1:][np.diff(run.frame_recv_s) > STALL_GAP_S]])
    for s in segment_starts(run, capture, horizon_s):
        if np.any((stalls >= s - SMOOTH_S) & (stalls <= s + horizon_s)):
            continue
        state = [_interp(s, capture, v) for v in (run.frame_x_m, run.frame_y_m, yaw)]
        speeds = [_interp(s, run.reading_s - MEAN_AGE_S, v) for v in (run.reading_left_mps,
                                                                       run.reading_right_mps)]
        if None in state or None in speeds:
            continue
        starts.append(float(s))
        frames.append(_window(capture, s, horizon_s))
        readings.append(_window(run.reading_s, s, horizon_s))
    return Plan(tuple(starts), tuple(frames), tuple(readings))


def predict(run: LabRun, scenario: Scenario, horizon_s: float,
            plan: Plan | None = None, e_age_s: float = MEAN_AGE_S) -> Predictions:
    """Replay ``run`` in the twin of ``scenario`` with restarts every ``horizon_s`` [s], on the
    samples of ``plan`` (default: ``make_plan`` for this scenario); the ``E`` readings taken
    to be ``e_age_s`` old (``dspic.MEAN_AGE_S``; a fit moves it to see what its unknown
    phase costs)."""
    plan = plan or make_plan(run, scenario, horizon_s)
    physics = KheperaPhysics(scenario.physics.timestep_s, robot_model=scenario.robot_model)
    dt = scenario.physics.timestep_s
    # The twin's command link applies a command on the first physics step at or after
    # send + latency (drive.due_ns), dt / 2 later on average: so does the replay, smoothly.
    effect = np.maximum.accumulate(run.command_send_s + scenario.link.latency_s + 0.5 * dt)
    capture = run.capture_s(scenario.mocap.latency_s)
    yaw_meas = np.unwrap(run.frame_yaw_rad)
    rows: dict[str, list] = {k: [] for k in Predictions._fields if k != "segments"}
    for s, frames, readings in zip(*plan, strict=True):
        state = [_smoothed(s, capture, v) for v in (run.frame_x_m, run.frame_y_m, yaw_meas)]
        speeds = [float(np.interp(s, run.reading_s - e_age_s, v))  # E is 10 ms old
                  for v in (run.reading_left_mps, run.reading_right_mps)]
        physics.reset_rolling(*state, *speeds)
        i = int(np.searchsorted(effect, s, side="right")) - 1
        if i >= 0:
            physics.set_wheel_speeds(run.command_left_mps[i], run.command_right_mps[i])
        events = _events(s, effect, capture, run.reading_s - e_age_s, i + 1, frames,
                         readings)
        t = s
        for when, kind, index in events:
            _advance(physics, when - t, dt)
            t = when
            if kind == 0:
                physics.set_wheel_speeds(run.command_left_mps[index],
                                         run.command_right_mps[index])
            elif kind == 1:
                x, y, yaw = physics.pose()
                rows["frame_since_s"].append(when - s)
                rows["x_pred"].append(x)
                rows["y_pred"].append(y)
                rows["yaw_pred"].append(yaw)
                rows["x_meas"].append(run.frame_x_m[index])
                rows["y_meas"].append(run.frame_y_m[index])
                rows["yaw_meas"].append(run.frame_yaw_rad[index])
            else:
                left, right = physics.wheel_speeds()
                rows["reading_since_s"].append(when - s)
                rows["left_pred"].append(left)
                rows["right_pred"].append(right)
                rows["left_meas"].append(run.reading_left_mps[index])
                rows["right_meas"].append(run.reading_right_mps[index])
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()}
    return Predictions(**arrays, segments=np.asarray(plan.starts, dtype=np.float64))


def _events(start: float, effect: np.ndarray, capture: np.ndarray, reading_s: np.ndarray,
            first_command: int, frames: np.ndarray, readings: np.ndarray
            ) -> list[tuple[float, int, int]]:
    """(time, kind, index) after ``start`` in time order: kind 0 a command taking effect (up
    to the last sample), 1 a frame, 2 a reading. At equal times a command comes first (a
    sample sees the command that starts then). Every planned sample is kept: one that a trial
    latency moves to or before the restart is taken at the restart instant, so a fit always
    compares the same samples (least squares needs a fixed number of residuals)."""
    samples = [(float(capture[j]), 1, int(j)) for j in frames]
    samples += [(float(reading_s[j]), 2, int(j)) for j in readings]
    end = max((t for t, _, _ in samples), default=start)
    b = int(np.searchsorted(effect, end, side="right"))
    out = [(float(effect[j]), 0, j) for j in range(first_command, b) if effect[j] > start]
    out.extend((max(t, start), kind, j) for t, kind, j in samples)
    out.sort()
    return out


def heading_error(pred: Predictions) -> np.ndarray:
    """Predicted minus measured yaw, wrapped [rad]."""
    return wrap(pred.yaw_pred - pred.yaw_meas)


def position_error(pred: Predictions) -> np.ndarray:
    """Distance between predicted and measured position [m]."""
    return np.hypot(pred.x_pred - pred.x_meas, pred.y_pred - pred.y_meas)
