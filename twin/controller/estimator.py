"""Range and range-rate from MoCap positions, exactly as the paper's lab loop computes them.

r(K) = |p(K) - H|; rdot(K) = (r(K) - r(K-1)) / T with T the measured time between the two
ticks whose ranges are differenced (the loop period when no frame was lost), and rdot(0) = 0;
with ``frame_clock`` (``estimator.kind = "euler_stamp"``) T is the time between the two frames'
capture stamps instead. The compiled loop (``twin/sim/compiled``) mirrors this arithmetic.
Every other estimator, and range from a ranging radio, is ``range_pipeline``'s.
"""

from __future__ import annotations

import math

from twin.robot.mocap import MocapFrame
from twin.units import NS_PER_S


class RangeRateEstimator:
    """Euler-difference range-rate on the controller clock.

    Args:
        target_xy: known target position H [m].
        frame_clock: difference over the frames' capture stamps, not the controller's clock.
    """

    def __init__(self, target_xy: tuple[float, float], frame_clock: bool = False) -> None:
        self.target_x, self.target_y = float(target_xy[0]), float(target_xy[1])
        self.frame_clock = frame_clock
        self.reset()

    def reset(self) -> None:
        """Forget the previous range: the next update returns rdot = 0."""
        self._last_range: float | None = None
        self._last_time_s = 0.0
        self.range_m = math.nan
        self.range_rate_mps = 0.0
        self.period_s = math.nan

    def update(self, x_m: float, y_m: float, now_s: float) -> tuple[float, float, float]:
        """New measurement at controller time ``now_s`` [s] -> (r [m], rdot [m/s], T [s])."""
        r = math.hypot(x_m - self.target_x, y_m - self.target_y)
        if self._last_range is None:
            rdot, period = 0.0, math.nan
        else:
            period = now_s - self._last_time_s
            rdot = (r - self._last_range) / period if period > 0 else self.range_rate_mps
        self._last_range, self._last_time_s = r, now_s
        self.range_m, self.range_rate_mps, self.period_s = r, rdot, period
        return r, rdot, period

    def update_frame(self, frame: MocapFrame, now_ns: int) -> tuple[float, float, float, float]:
        """A new valid frame at controller time ``now_ns`` [ns] -> (r, rdot, T, r): the range
        the law uses and the range measured are the same here (``range_pipeline`` differs)."""
        stamp_ns = frame.capture_ns if self.frame_clock else now_ns
        r, rdot, period = self.update(frame.x_m, frame.y_m, stamp_ns / NS_PER_S)
        return r, rdot, period, r
