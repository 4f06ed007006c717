"""Simulated Qualisys MoCap: frames at a fixed rate with Gaussian noise, latency and occlusion.

Frame n is captured at ``n * period`` and arrives at the consumer ``latency`` later. All noise and
occlusion is drawn up front, in vectorised blocks, from the generators handed in, so frame n has
the same noise whichever frames are actually read (the offline loop reads only those a controller
tick will use; ``twin serve`` streams all of them).

Occlusion is a two-state Markov chain (Gilbert model) per frame: the stationary fraction of lost
frames is ``dropout_rate`` and the mean length of a loss burst is ``dropout_burst_s``. Scheduled
``blackouts_s`` windows lose every frame captured inside them. A lost frame carries NaN pose, as
QTM sends an occluded rigid body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from twin.control.bearing import TWO_PI
from twin.units import NS_PER_S

_new = tuple.__new__  # builds a named tuple in C, for the per-frame path


@dataclass(frozen=True)
class MocapConfig:
    """Simulated QTM: frame rate [Hz], Gaussian noise [m], [rad], latency [s], occlusion.

    z_noise_m [m], tilt_noise_rad [rad]: noise of the height and of roll/pitch, used only by the
    6D stream of ``twin serve`` (``twin.qtm.pose_noise``); the planar frames here ignore them.
    """

    rate_hz: float
    position_noise_m: float
    yaw_noise_rad: float
    latency_s: float
    dropout_rate: float
    dropout_burst_s: float
    blackouts_s: tuple[tuple[float, float], ...]
    z_noise_m: float = 0.0
    tilt_noise_rad: float = 0.0

    @property
    def period_ns(self) -> int:
        return round(NS_PER_S / self.rate_hz)


class MocapFrame(NamedTuple):
    """One 6-DOF frame of the robot's rigid body (planar part): NaN pose when occluded.

    target_x_m, target_y_m: the target's measured position in the same frame [m], where the
    MoCap tracks the target as a body of its own (a moving ``[target]``); NaN where it does not
    (a still target: the controller uses the scenario's H)."""

    frame_number: int
    capture_ns: int
    arrival_ns: int
    x_m: float
    y_m: float
    yaw_rad: float
    valid: bool
    target_x_m: float = math.nan
    target_y_m: float = math.nan


def gilbert_losses(
    n: int, rate: float, burst_frames: float, rng: np.random.Generator
) -> np.ndarray:
    """Boolean loss mask of n frames from a two-state Markov chain.

    Frame 0 is lost when u_0 < rate; then frame i is lost when u_i < enter after a good frame and
    when u_i >= leave after a lost one (leave = 1 / burst_frames, enter so that P(lost) = rate).
    Vectorised exactly: per frame the rule is "lost", "good", "as before" (u_i >= both) or
    "the opposite" (u_i < both), so the state is the last fixed frame's state flipped once per
    "opposite" frame since.

    Args:
        n: number of frames.
        rate: stationary probability that a frame is lost [-], in [0, 1).
        burst_frames: mean length of a loss burst [frames], >= 1.
        rng: generator the uniform draws come from (one block of n draws).
    """
    if rate <= 0 or n == 0:
        return np.zeros(n, dtype=bool)
    leave = 1.0 / max(burst_frames, 1.0)  # P(lost -> good)
    enter = min(1.0, rate * leave / (1.0 - rate))  # P(good -> lost), so that P(lost) = rate
    draws = rng.random(n)
    after_good, after_lost = draws < enter, draws >= leave
    fixed = after_good == after_lost  # the same next state either way
    fixed[0] = True
    fixed_state = after_good.copy()
    fixed_state[0] = draws[0] < rate
    flips = np.cumsum(~fixed & after_good)  # "the opposite": lost after good, good after lost
    last_fixed = np.maximum.accumulate(np.where(fixed, np.arange(n), 0))
    return fixed_state[last_fixed] ^ ((flips - flips[last_fixed]) % 2 == 1)


class MocapSensor:
    """Noisy, delayed, occluded frames of the robot's planar pose, and of the target's position
    where it tracks the target as a body of its own (``target_noise_rng`` given, a moving
    ``[target]``): the same capture instant, latency and occlusion as the robot's body, its own
    Gaussian position noise of ``position_noise_m`` per axis, drawn up front (frame n's noise
    does not depend on which frames are read, and the robot's draws are those without it)."""

    def __init__(
        self,
        config: MocapConfig,
        duration_ns: int,
        noise_rng: np.random.Generator,
        dropout_rng: np.random.Generator,
        target_noise_rng: np.random.Generator | None = None,
    ) -> None:
        self.config = config
        self.period_ns = config.period_ns
        self.latency_ns = round(config.latency_s * NS_PER_S)
        self.frame_count = duration_ns // self.period_ns + 2
        scale = np.array([config.position_noise_m, config.position_noise_m, config.yaw_noise_rad])
        self._noise = noise_rng.standard_normal((self.frame_count, 3)) * scale
        burst = config.dropout_burst_s * config.rate_hz
        self._lost = gilbert_losses(self.frame_count, config.dropout_rate, burst, dropout_rng)
        captures = np.arange(self.frame_count) * (self.period_ns / NS_PER_S)
        for start, end in config.blackouts_s:
            self._lost |= (captures >= start) & (captures < end)
        self._lost_list: list[bool] = self._lost.tolist()  # per-frame reads without numpy
        self._noise_rows: list[list[float]] = self._noise.tolist()
        self._target_rows: list[list[float]] | None = None
        if target_noise_rng is not None:
            target_noise = target_noise_rng.standard_normal((self.frame_count, 2))
            self._target_rows = (target_noise * config.position_noise_m).tolist()

    @property
    def tracks_target(self) -> bool:
        """Whether frames carry the target's measured position (a target body of its own)."""
        return self._target_rows is not None

    @property
    def lost_mask(self) -> np.ndarray:
        """Which frames are occluded (read-only)."""
        view = self._lost.view()
        view.flags.writeable = False
        return view

    @property
    def noise_table(self) -> np.ndarray:
        """Frame n's noise (dx [m], dy [m], dyaw [rad]) in row n, C-contiguous (read-only)."""
        view = self._noise.view()
        view.flags.writeable = False
        return view

    def newest_frame_number(self, t_ns: int) -> int:
        """Number of the newest frame that has arrived by ``t_ns`` (-1 when none has)."""
        if t_ns < self.latency_ns:
            return -1
        return min((t_ns - self.latency_ns) // self.period_ns, self.frame_count - 1)

    def measure(self, n: int, x_m: float, y_m: float, yaw_rad: float) -> MocapFrame:
        """Frame n of the true pose (x_m, y_m, yaw_rad) captured at its capture time."""
        capture = n * self.period_ns
        arrival = capture + self.latency_ns
        if self._lost_list[n]:
            return _new(MocapFrame, (n, capture, arrival, math.nan, math.nan, math.nan, False,
                                      math.nan, math.nan))
        dx, dy, dyaw = self._noise_rows[n]
        yaw = math.remainder(yaw_rad + dyaw, TWO_PI)
        return _new(MocapFrame, (n, capture, arrival, x_m + dx, y_m + dy, yaw, True, math.nan,
                                  math.nan))

    def measure_with_target(self, n: int, x_m: float, y_m: float, yaw_rad: float,
                            target_x_m: float, target_y_m: float) -> MocapFrame:
        """Frame n of the robot's true pose and the target's true position (target_x_m,
        target_y_m) [m], both at its capture time (``tracks_target`` must hold)."""
        frame = self.measure(n, x_m, y_m, yaw_rad)
        if not frame.valid:
            return frame
        tx, ty = self._target_rows[n]
        return frame._replace(target_x_m=target_x_m + tx, target_y_m=target_y_m + ty)
