"""Range-rate as the slope of a least-squares line through the readings of a sliding window.

Over the readings (t_i, z_i) of the last W seconds (t_i > t_n - W), with t relative to the
newest stamp t_n:

    rdot = sum (t_i - tbar)(z_i - zbar) / sum (t_i - tbar)^2,   r(t_n) = zbar + rdot (t_n - tbar).

For N readings spread evenly over W, the slope's noise variance is 12 sigma^2 / (N W^2) and a
range acceleration a makes the slope lag by a W / 2 (it is the slope at the window's middle);
``twin.scenario.sensing`` picks the W that minimises their sum. Gate: a reading farther from the
line's prediction than g * sqrt(sigma^2 (1 + (4N + 2) / (N (N - 1))) + (sigma_a W^2 / 4)^2) (the
noise of a line through N readings predicted one reading on, plus what its curvature lag can
reach) is an outlier and is left out; ``MAX_REJECTS`` in a row restart the window from it.
"""

from __future__ import annotations

import math
from collections import deque

from twin.controller.kalman import MAX_REJECTS


class SlidingLineFit:
    """The fit of the module docstring.

    Args:
        window_s: window W [s], > 0.
        noise_std_m: range noise sigma [m], > 0 (for the gate).
        accel_std_mps2: range-acceleration std sigma_a [m/s^2] (for the gate).
        gate_sigma: gate g [std]; 0 turns gating off.
    """

    def __init__(
        self, window_s: float, noise_std_m: float, accel_std_mps2: float, gate_sigma: float
    ) -> None:
        self.window_s = window_s
        self.noise_var = noise_std_m * noise_std_m
        self.lag_var = (accel_std_mps2 * window_s * window_s / 4.0) ** 2
        self.gate2 = gate_sigma * gate_sigma
        self.rejected = 0
        self.reset()

    def reset(self) -> None:
        """Forget every reading: the next one starts a new window at rdot = 0."""
        self.points: deque[tuple[float, float]] = deque()
        self.started = False
        self.t_s = math.nan
        self.range_m = math.nan
        self.rate_mps = 0.0
        self.rejects_in_row = 0

    def step(self, t_s: float, z: float) -> bool:
        """Reading z [m] taken at t_s [s]; returns whether it was used (False: gated out)."""
        n = len(self.points)
        if self.gate2 > 0.0 and n >= 2:
            predicted = self.range_m + self.rate_mps * (t_s - self.t_s)
            spread = 1.0 + (4 * n + 2) / (n * (n - 1))
            limit2 = self.gate2 * (self.noise_var * spread + self.lag_var)
            if (z - predicted) ** 2 > limit2:
                self.rejected += 1
                self.rejects_in_row += 1
                if self.rejects_in_row < MAX_REJECTS:
                    return False
                self.points.clear()
        self.rejects_in_row = 0
        points = self.points
        points.append((t_s, z))
        while points[0][0] <= t_s - self.window_s:
            points.popleft()
        self.started, self.t_s = True, t_s
        count = len(points)
        if count == 1:
            self.range_m, self.rate_mps = z, 0.0
            return True
        tbar = sum(p[0] - t_s for p in points) / count
        zbar = sum(p[1] for p in points) / count
        stt = sum((p[0] - t_s - tbar) ** 2 for p in points)
        stz = sum((p[0] - t_s - tbar) * (p[1] - zbar) for p in points)
        self.rate_mps = stz / stt if stt > 0.0 else 0.0
        self.range_m = zbar - self.rate_mps * tbar
        return True
