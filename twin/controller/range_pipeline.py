"""Range and range-rate for every estimator kind and range source: readings in, (r, rdot) out.

Readings: with ``ranging.source = "mocap"`` one per new valid MoCap frame, z = |p - H| (H the
frame's measured target where the MoCap tracks it, else the scenario's) stamped
with the frame's capture and arrival times; with "radio" the radio readings that have arrived by
the tick, from a ``RangeFeed`` that the offline loop or the lab runner attaches.

- ``euler_loop``: at an update with new readings, r = the newest z and
  rdot = (r - r_prev) / T, T the controller time since the previous update that had readings
  (the paper's method); rdot = 0 at the first.
- ``euler_stamp``: the same with T the difference of the two readings' capture stamps.
- ``kalman``, ``alpha_beta``, ``line_fit``: every reading in order, at its capture stamp; the
  law gets the filter's range-rate and its range predicted to the tick over the time since the
  newest reading arrived, r + rdot (now - arrival) (the sensor's own latency is not known to a
  controller and is not made up for).

When no reading is new the previous output is held (a filter's range predicted to the tick);
``reading_time_s`` and ``reading_arrival_s`` are the capture and arrival stamps of the newest
reading taken (one a filter gates out as an outlier included: its state is predicted to that
stamp), so they too are held. ``newest_arrival_ns`` tells the controller's watchdog how long the
radio has been silent.
``reset`` (after a watchdog stop) restarts the estimate: rdot = 0 at the next reading. With
MoCap and an Euler kind, ``make_estimator`` returns the paper's ``RangeRateEstimator`` itself.
"""

from __future__ import annotations

import math

from twin.controller.alpha_beta import AlphaBetaFilter
from twin.controller.estimator import RangeRateEstimator, euler_rate
from twin.controller.kalman import ConstantVelocityKalman
from twin.controller.line_fit import SlidingLineFit
from twin.controller.protocols import Estimator, RangeFilter
from twin.robot.mocap import MocapFrame
from twin.robot.ranging import RangeFeed, RangeReading, RangingConfig
from twin.scenario import EstimatorConfig, Scenario
from twin.units import NS_PER_S

EULER_KINDS = ("euler_loop", "euler_stamp")


def make_filter(config: EstimatorConfig, speed_mps: float) -> RangeFilter:
    """The filter of a filtering ``kind`` with its tuning (``config`` as validated)."""
    sigma, accel, gate = config.noise_std_m, config.accel_std_mps2, config.gate_sigma
    if config.kind == "kalman":
        return ConstantVelocityKalman(sigma, accel, speed_mps, gate)
    if config.kind == "alpha_beta":
        return AlphaBetaFilter(sigma, accel, 1.0 / config.sample_rate_hz, gate)
    if config.kind == "line_fit":
        return SlidingLineFit(config.window_s, sigma, accel, gate)
    raise ValueError(f"estimator kind {config.kind!r} is not a filter")


class RangeRatePipeline:
    """The estimator of the module docstring for one kind and one range source (an
    ``Estimator``, running a ``RangeFilter`` for the filtering kinds).

    Args:
        config: the validated ``[estimator]``.
        ranging: the validated ``[ranging]``.
        target_xy: known target position H [m] (for range from MoCap).
        speed_mps: the robot's speed V [m/s] (the filters' prior on |rdot|).
    """

    def __init__(
        self,
        config: EstimatorConfig,
        ranging: RangingConfig,
        target_xy: tuple[float, float],
        speed_mps: float,
    ) -> None:
        self.kind = config.kind
        self.radio = ranging.radio
        self.target_x, self.target_y = float(target_xy[0]), float(target_xy[1])
        self.filter: RangeFilter | None = (
            None if self.kind in EULER_KINDS else make_filter(config, speed_mps))
        self.stamp_clock = self.kind == "euler_stamp"
        self.feed: RangeFeed | None = None
        self._inbox: list[RangeReading] = []
        self._heard = False
        self.newest_arrival_ns = 0
        """When the newest radio reading arrived [ns] (the radio-silence watchdog's clock)."""
        self.reading_m = math.nan
        self.reading_time_s = math.nan
        """Capture stamp of the newest reading taken [s] (NaN before the first)."""
        self.reading_arrival_s = math.nan
        """When that reading arrived [s, controller clock] (NaN before the first)."""
        self.range_m, self.range_rate_mps, self.period_s = math.nan, 0.0, math.nan
        self._arrival_ns = 0
        self.reset()

    def attach(self, feed: RangeFeed) -> None:
        """The radio readings' feed (``ranging.source = "radio"``)."""
        self.feed = feed

    def reset(self) -> None:
        """Restart the estimate: the next reading gives rdot = 0."""
        self._last_z: float | None = None
        self._last_t = math.nan
        if self.filter is not None:
            self.filter.reset()

    def _frame_range(self, frame: MocapFrame) -> float:
        """|p - H| [m], H the frame's measured target where finite, else the known one."""
        if frame.target_x_m == frame.target_x_m:
            return math.hypot(frame.x_m - frame.target_x_m, frame.y_m - frame.target_y_m)
        return math.hypot(frame.x_m - self.target_x, frame.y_m - self.target_y)

    def _take(self, frame: MocapFrame | None, now_ns: int) -> None:
        if self.feed is None:
            raise RuntimeError(
                'ranging.source = "radio" needs a RangeFeed attached to the estimator (the '
                "offline loop and the lab runner attach one)"
            )
        hint = self._frame_range(frame) if self.feed.emulate and frame is not None else math.nan
        new = self.feed.take(now_ns, hint)
        if new:
            self._inbox += new
            self._heard = True
            self.newest_arrival_ns = new[-1].arrival_ns

    def has_range(self, frame: MocapFrame | None, now_ns: int) -> bool:
        """Whether any range has arrived by ``now_ns`` (always, with MoCap as the source)."""
        if not self.radio:
            return True
        self._take(frame, now_ns)
        return self._heard

    def update_frame(self, frame: MocapFrame, now_ns: int) -> tuple[float, float, float, float]:
        """A new valid frame at controller time ``now_ns`` [ns] -> (r for the law [m],
        rdot [m/s], T [s], newest range reading [m])."""
        if self.radio:
            self._take(frame, now_ns)
            readings, self._inbox = self._inbox, []
        else:
            z = self._frame_range(frame)
            readings = [RangeReading(frame.frame_number, frame.capture_ns, frame.arrival_ns, z)]
        if readings:
            newest = readings[-1]
            self.reading_m = newest.range_m
            self.reading_time_s = newest.capture_ns / NS_PER_S
            self.reading_arrival_s = newest.arrival_ns / NS_PER_S
            if self.filter is None:
                self._difference(readings[-1], now_ns)
            else:
                self._filter(readings)
        f = self.filter
        if f is not None and f.started:
            horizon = (now_ns - self._arrival_ns) / NS_PER_S
            self.range_m = f.range_m + f.rate_mps * horizon
            self.range_rate_mps = f.rate_mps
        return self.range_m, self.range_rate_mps, self.period_s, self.reading_m

    def _difference(self, reading: RangeReading, now_ns: int) -> None:
        z = reading.range_m
        t = (reading.capture_ns if self.stamp_clock else now_ns) / NS_PER_S
        rdot, period = euler_rate(z, t, self._last_z, self._last_t, self.range_rate_mps)
        self._last_z, self._last_t = z, t
        self.range_m, self.range_rate_mps, self.period_s = z, rdot, period

    def _filter(self, readings: list[RangeReading]) -> None:
        f = self.filter
        for reading in readings:
            before = f.t_s
            f.step(reading.capture_ns / NS_PER_S, reading.range_m)
            self.period_s = f.t_s - before
        self._arrival_ns = readings[-1].arrival_ns


def make_estimator(scenario: Scenario) -> Estimator:
    """The scenario's range-rate estimator: the paper's Euler difference on MoCap range as it
    always was (the compiled loop mirrors it), or the pipeline for any other kind or source."""
    kind, target = scenario.estimator.kind, (scenario.target.x_m, scenario.target.y_m)
    if not scenario.ranging.radio and kind in EULER_KINDS:
        return RangeRateEstimator(target, frame_clock=kind == "euler_stamp")
    return RangeRatePipeline(
        scenario.estimator, scenario.ranging, target, scenario.robot.speed_mps
    )
