"""Ablations of the law's (r, rdot) on the offline twin (``[ablation]``, docs/ranging-finding.md).

The controller's estimator is wrapped (``AblatedEstimator``): every tick with a new valid frame
the estimator runs as usual, and what it returns to the law is then replaced, by
``ablation.mode``, with the plant's ground truth at that tick:

- ``"range_noise_only"``: (r_est, rdot_true);
- ``"rate_noise_only"``: (r_true, rdot_est);
- ``"delay_only"``: (r_true(t - D), rdot_true(t - D)), D = ``ablation.delay_s`` [s].

The truth at tick time t is the trace's own: r_true = |p - H| [m] of the physics' pose and target
body (H moves with a moving ``[target]``) and rdot_true = -v cos(theta) (- dH/dt . (p - H) / r for
a moving target) [m/s], v = (v_left + v_right) / 2 the actual rim speeds [m/s] and theta the true
bearing (``range_m`` and ``range_rate_true_mps`` of the trace). The delayed truth is interpolated
linearly between the ticks the wrapper saw (one per new frame, every tick of a loop slower than
MoCap); before the first of them plus D it is the first tick's truth (the run has no earlier
truth). The radio's reading, the filter's T and its state are the estimator's, untouched: only the
pair the law sees changes. The lab has no truth, so this lives here and the compiled loop refuses
an ablated scenario (``glue.supports``).
"""

from __future__ import annotations

import bisect
import math

from twin.control.bearing import bearing_rad
from twin.controller.protocols import Estimator
from twin.robot.mocap import MocapFrame
from twin.robot.physics import KheperaPhysics
from twin.robot.ranging import RangeFeed
from twin.scenario import Scenario
from twin.scenario.target_motion import TargetPath, target_path
from twin.units import NS_PER_S


class TruthHistory:
    """The plant's true (r [m], rdot [m/s]) at the instants it was asked for, in time order."""

    def __init__(self, physics: KheperaPhysics, target: TargetPath) -> None:
        self.physics = physics
        self.target = target
        """H(t): the physics' target body follows it; its velocity enters rdot when it moves."""
        self.times_s: list[float] = []
        self.ranges_m: list[float] = []
        self.rates_mps: list[float] = []

    def now(self, t_s: float) -> tuple[float, float]:
        """The truth of the physics' present state, recorded as the truth at ``t_s`` [s]:
        r = |p - H| [m] with H the physics' target body, rdot = -(v_l + v_r)/2 cos(theta)
        - dH/dt . (p - H) / r [m/s] (the second term only for a moving target)."""
        x, y, yaw = self.physics.pose()
        left, right = self.physics.wheel_speeds()
        hx, hy = self.physics.target_position()
        r = math.hypot(x - hx, y - hy)
        theta = bearing_rad(yaw, x, y, hx, hy)
        rdot = -(0.5 * (left + right)) * math.cos(theta)
        if self.target.moving:
            vx, vy = self.target.velocity(self.physics.time_s)
            rdot -= (vx * (x - hx) + vy * (y - hy)) / r
        self.times_s.append(t_s)
        self.ranges_m.append(r)
        self.rates_mps.append(rdot)
        return r, rdot

    def at(self, t_s: float) -> tuple[float, float]:
        """The recorded truth at ``t_s`` [s]: linear between the two recorded instants around it,
        the first (last) recorded value before (after) them. Needs one recorded instant."""
        times = self.times_s
        j = bisect.bisect_right(times, t_s)
        if j == 0:
            return self.ranges_m[0], self.rates_mps[0]
        if j == len(times):
            return self.ranges_m[-1], self.rates_mps[-1]
        t0, t1 = times[j - 1], times[j]
        w = (t_s - t0) / (t1 - t0)
        r = self.ranges_m[j - 1] + w * (self.ranges_m[j] - self.ranges_m[j - 1])
        rdot = self.rates_mps[j - 1] + w * (self.rates_mps[j] - self.rates_mps[j - 1])
        return r, rdot


class AblatedEstimator:
    """An ``Estimator`` that runs ``inner`` and hands the law the ablated (r, rdot).

    mode: ``"range_noise_only"``, ``"rate_noise_only"`` or ``"delay_only"``; delay_s: D [s] for
    ``"delay_only"``; truth: where the ground truth comes from.
    """

    def __init__(self, inner: Estimator, mode: str, delay_s: float, truth: TruthHistory) -> None:
        if mode not in ("range_noise_only", "rate_noise_only", "delay_only"):
            raise ValueError(f"ablation mode {mode!r} substitutes nothing")
        self.inner, self.mode, self.delay_s, self.truth = inner, mode, delay_s, truth
        self._truth_time_s = self._tick_s = math.nan

    @property
    def newest_arrival_ns(self) -> int:
        """The inner estimator's (the radio-silence watchdog's clock)."""
        return self.inner.newest_arrival_ns

    @property
    def reading_time_s(self) -> float:
        """The capture stamp the law's values stand for: the inner estimator's newest reading,
        or, with ``"delay_only"``, the instant of the delayed truth [s]."""
        if self.mode == "delay_only":
            return self._truth_time_s
        return self.inner.reading_time_s

    @property
    def reading_arrival_s(self) -> float:
        """The inner estimator's newest reading's arrival [s] (the tick, for ``"delay_only"``)."""
        if self.mode == "delay_only":
            return self._tick_s
        return self.inner.reading_arrival_s

    def attach(self, feed: RangeFeed) -> None:
        self.inner.attach(feed)

    def has_range(self, frame: MocapFrame | None, now_ns: int) -> bool:
        return self.inner.has_range(frame, now_ns)

    def reset(self) -> None:
        self.inner.reset()

    def update_frame(self, frame: MocapFrame, now_ns: int) -> tuple[float, float, float, float]:
        """The inner estimator's update, then (r, rdot) replaced by ``mode``; T and the newest
        reading are the inner estimator's."""
        r_est, rdot_est, period, reading = self.inner.update_frame(frame, now_ns)
        now_s = now_ns / NS_PER_S
        r_true, rdot_true = self.truth.now(now_s)
        if self.mode == "range_noise_only":
            return r_est, rdot_true, period, reading
        if self.mode == "rate_noise_only":
            return r_true, rdot_est, period, reading
        self._truth_time_s, self._tick_s = now_s - self.delay_s, now_s
        r_old, rdot_old = self.truth.at(self._truth_time_s)
        return r_old, rdot_old, period, reading


def ablate(scenario: Scenario, estimator: Estimator,
           physics: KheperaPhysics) -> Estimator:
    """``estimator`` wrapped for the scenario's ``[ablation]`` (itself when it is off)."""
    a = scenario.ablation
    if not a.active:
        return estimator
    truth = TruthHistory(physics, target_path(scenario))
    return AblatedEstimator(estimator, a.mode, a.delay_s, truth)
