"""The two interfaces of range-rate estimation: ``RangeFilter`` and ``Estimator``.

Units everywhere: range [m], range-rate [m/s], times in seconds [s] for a filter (reading
stamps) and in integer nanoseconds [ns] on the controller's clock for an estimator.

- ``RangeFilter``: a filter of range readings, fed one reading at a time in capture order
  (``ConstantVelocityKalman``, ``AlphaBetaFilter``, ``SlidingLineFit``); the pipeline
  (``range_pipeline``) runs it.
- ``Estimator``: what the controller asks of its range-rate estimator each tick with a new
  valid MoCap frame (the paper's Euler difference ``RangeRateEstimator``, or
  ``RangeRatePipeline`` for a filter or a ranging radio).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from twin.robot.mocap import MocapFrame
from twin.robot.ranging import RangeFeed


@runtime_checkable
class RangeFilter(Protocol):
    """A range filter: reading z [m] taken at t_s [s] in, range and range-rate estimate out.

    Attributes, as of the newest reading used:
        started: whether a reading has started the filter since the last ``reset``.
        t_s: stamp of the newest reading [s] (NaN before the first).
        range_m: the range estimate at ``t_s`` [m] (NaN before the first reading).
        rate_mps: the range-rate estimate [m/s] (0 at the first reading).
        rejected: readings gated out since construction [-] (``reset`` keeps the count).
    """

    started: bool
    t_s: float
    range_m: float
    rate_mps: float
    rejected: int

    def reset(self) -> None:
        """Forget the state: the next reading starts the filter again at rdot = 0."""

    def step(self, t_s: float, z: float) -> bool:
        """Take reading z [m] stamped t_s [s] (non-decreasing); returns whether it was used
        (False: gated out as an outlier; the state is then only predicted to ``t_s``)."""


@runtime_checkable
class Estimator(Protocol):
    """The controller's range-rate estimator, on the controller's clock [ns].

    Attributes:
        newest_arrival_ns: when the newest range reading arrived [ns] (the radio-silence
            watchdog's clock; stays 0 with range from MoCap).
        reading_time_s: capture stamp of the newest range reading the estimate is built from
            [s] (a MoCap frame's capture stamp or a radio reading's; NaN before the first).
        reading_arrival_s: when that reading arrived [s, controller clock] (NaN before).
    """

    newest_arrival_ns: int
    reading_time_s: float
    reading_arrival_s: float

    def attach(self, feed: RangeFeed) -> None:
        """Take range readings from ``feed`` (``ranging.source = "radio"``)."""

    def has_range(self, frame: MocapFrame | None, now_ns: int) -> bool:
        """Whether any range has arrived by ``now_ns`` [ns] (always, with range from MoCap)."""

    def reset(self) -> None:
        """Restart the estimate (after a watchdog stop): rdot = 0 at the next reading."""

    def update_frame(self, frame: MocapFrame, now_ns: int) -> tuple[float, float, float, float]:
        """A new valid frame at controller time ``now_ns`` [ns] -> (r for the law [m],
        rdot [m/s], T the time the difference or the filter step spans [s] (NaN at the first
        reading), the newest range reading [m])."""
