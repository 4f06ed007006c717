"""Range and range-rate from MoCap positions, exactly as the paper's lab loop computes them.

r(K) = |p(K) - H|, H the target's position in the frame where the MoCap measures it (a moving
target), else the scenario's; rdot(K) = (r(K) - r(K-1)) / T with T the measured time between the
two ticks whose ranges are differenced (the loop period when no frame was lost), and rdot(0) = 0;
with ``frame_clock`` (``estimator.kind = "euler_stamp"``) T is the time between the two frames'
capture stamps instead. ``euler_rate`` is the difference, the one place it is written (the
pipeline's Euler kinds call it too). The compiled loop (``twin/sim/compiled``) mirrors this
arithmetic. Every other estimator, and range from a ranging radio, is ``range_pipeline``'s.
"""

from __future__ import annotations

import math

from twin.robot.mocap import MocapFrame
from twin.robot.ranging import RangeFeed
from twin.units import NS_PER_S


def euler_rate(
    z: float, t_s: float, last_z: float | None, last_t_s: float, held_rate_mps: float
) -> tuple[float, float]:
    """The paper's Euler difference: (rdot [m/s], T [s]) for range z [m] at time t_s [s].

    rdot = (z - last_z) / T with T = t_s - last_t_s [s]; rdot = 0 and T = NaN at the first
    range (``last_z`` None); ``held_rate_mps`` [m/s] is kept when T <= 0 (two ranges at one
    instant).
    """
    if last_z is None:
        return 0.0, math.nan
    period = t_s - last_t_s
    return ((z - last_z) / period if period > 0 else held_rate_mps), period


class RangeRateEstimator:
    """Euler-difference range-rate on the controller clock, range from MoCap (an ``Estimator``).

    Args:
        target_xy: known target position H [m].
        frame_clock: difference over the frames' capture stamps, not the controller's clock.
    """

    def __init__(self, target_xy: tuple[float, float], frame_clock: bool = False) -> None:
        self.target_x, self.target_y = float(target_xy[0]), float(target_xy[1])
        self.frame_clock = frame_clock
        self.newest_arrival_ns = 0
        """Stays 0: range comes from MoCap, so there is no radio to fall silent."""
        self.reading_time_s = math.nan
        """Capture stamp of the frame the range came from [s] (NaN before the first)."""
        self.reading_arrival_s = math.nan
        """When that frame arrived [s, controller clock] (NaN before the first)."""
        self.reset()

    def reset(self) -> None:
        """Forget the previous range: the next update returns rdot = 0."""
        self._last_range: float | None = None
        self._last_time_s = 0.0
        self.range_m = math.nan
        self.range_rate_mps = 0.0
        self.period_s = math.nan

    def update(self, x_m: float, y_m: float, now_s: float, target_x_m: float = math.nan,
               target_y_m: float = math.nan) -> tuple[float, float, float]:
        """New measurement at controller time ``now_s`` [s] -> (r [m], rdot [m/s], T [s]).

        r = |p - H| with H the measured target (target_x_m, target_y_m) [m] where it is finite
        (a target the MoCap tracks), else the known H of the scenario."""
        if target_x_m == target_x_m:
            r = math.hypot(x_m - target_x_m, y_m - target_y_m)
        else:
            r = math.hypot(x_m - self.target_x, y_m - self.target_y)
        rdot, period = euler_rate(r, now_s, self._last_range, self._last_time_s,
                                  self.range_rate_mps)
        self._last_range, self._last_time_s = r, now_s
        self.range_m, self.range_rate_mps, self.period_s = r, rdot, period
        return r, rdot, period

    def update_frame(self, frame: MocapFrame, now_ns: int) -> tuple[float, float, float, float]:
        """A new valid frame at controller time ``now_ns`` [ns] -> (r, rdot, T, r): the range
        the law uses and the range measured are the same here (``range_pipeline`` differs).
        The frame's capture and arrival stamps become ``reading_time_s``, ``reading_arrival_s``."""
        stamp_ns = frame.capture_ns if self.frame_clock else now_ns
        self.reading_time_s = frame.capture_ns / NS_PER_S
        self.reading_arrival_s = frame.arrival_ns / NS_PER_S
        r, rdot, period = self.update(frame.x_m, frame.y_m, stamp_ns / NS_PER_S,
                                      frame.target_x_m, frame.target_y_m)
        return r, rdot, period, r

    def has_range(self, frame: MocapFrame | None, now_ns: int) -> bool:
        """Always: range comes with every MoCap frame."""
        return True

    def attach(self, feed: RangeFeed) -> None:
        """Refused: this estimator takes range from MoCap (``make_estimator`` builds a
        ``RangeRatePipeline`` for a radio)."""
        raise TypeError("RangeRateEstimator takes range from MoCap; a ranging radio's feed "
                        "needs RangeRatePipeline (make_estimator builds it)")
