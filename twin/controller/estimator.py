"""Range and range-rate from MoCap positions, exactly as the paper's lab loop computes them.

r(K) = |p(K) - H|; rdot(K) = (r(K) - r(K-1)) / T with T the measured time between the two
ticks whose ranges are differenced (the loop period when no frame was lost), and rdot(0) = 0.
"""

from __future__ import annotations

import math


class RangeRateEstimator:
    """Euler-difference range-rate on the controller clock.

    Args:
        target_xy: known target position H [m].
    """

    def __init__(self, target_xy: tuple[float, float]) -> None:
        self.target_x, self.target_y = float(target_xy[0]), float(target_xy[1])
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
