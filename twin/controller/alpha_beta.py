"""An alpha-beta filter on range, with the steady-state gains of the constant-velocity Kalman
filter for the same noise (Kalata's tracking index).

Per reading, dt after the previous one [s]:

    r^- = r + dt rdot,  nu = z - r^-,  r = r^- + alpha nu,  rdot = rdot + (beta / dt) nu.

Tuning (Kalata 1984, the discrete white-noise acceleration model of ``kalman``): with nominal
reading period T [s], range noise sigma [m] and range-acceleration std sigma_a [m/s^2], the
tracking index is lambda = sigma_a T^2 / sigma and

    alpha = -(lambda^2 + 8 lambda - (lambda + 4) sqrt(lambda^2 + 8 lambda)) / 8,
    beta  = (lambda^2 + 4 lambda - lambda sqrt(lambda^2 + 8 lambda)) / 4,

the Kalman filter's gains [alpha, beta / T] once its covariance has settled. Until then (the
n-th reading since a start) it uses the gains of the least-squares line through all n readings,
alpha_n = 2 (2n - 1) / (n (n + 1)), beta_n = 6 / (n (n + 1)), while they exceed the steady ones:
the usual start of an alpha-beta tracker (the second reading sets rdot by a two-point
difference), without which rdot would start at 0 and creep up at the steady gains. The
innovation variance is S = sigma^2 / (1 - alpha) in the steady state and
sigma^2 (1 + (4n + 2) / (n (n - 1))) after n start-up readings (a line through n readings,
predicted one period on); a reading with nu^2 > g^2 S is gated out as in ``kalman``
(``MAX_REJECTS`` in a row restart the range from the reading), from the third reading on.
"""

from __future__ import annotations

import math

from twin.controller.kalman import MAX_REJECTS


def kalata_gains(tracking_index: float) -> tuple[float, float]:
    """(alpha, beta) [-] of the steady-state constant-velocity filter for lambda > 0 [-]."""
    lam = tracking_index
    root = math.sqrt(lam * lam + 8.0 * lam)
    alpha = -(lam * lam + 8.0 * lam - (lam + 4.0) * root) / 8.0
    beta = (lam * lam + 4.0 * lam - lam * root) / 4.0
    return alpha, beta


class AlphaBetaFilter:
    """The filter of the module docstring.

    Args:
        noise_std_m: range noise sigma [m], > 0.
        accel_std_mps2: range-acceleration std sigma_a [m/s^2], > 0.
        period_s: nominal reading period T [s].
        gate_sigma: innovation gate g [std]; 0 turns gating off.
    """

    def __init__(
        self, noise_std_m: float, accel_std_mps2: float, period_s: float, gate_sigma: float
    ) -> None:
        self.period_s = period_s
        self.alpha, self.beta = kalata_gains(accel_std_mps2 * period_s**2 / noise_std_m)
        self.noise_var = noise_std_m**2
        self.innovation_var = self.noise_var / (1.0 - self.alpha)
        self.gate2 = gate_sigma * gate_sigma
        self.rejected = 0
        self.reset()

    def reset(self) -> None:
        """Forget the state: the next reading starts the filter at rdot = 0."""
        self.started = False
        self.t_s = math.nan
        self.range_m = math.nan
        self.rate_mps = 0.0
        self.rejects_in_row = 0
        self.count = 0

    def step(self, t_s: float, z: float) -> bool:
        """Reading z [m] taken at t_s [s]; returns whether it was used (False: gated out)."""
        if not self.started:
            self.started, self.t_s, self.range_m, self.rate_mps = True, t_s, z, 0.0
            self.count = 1
            return True
        dt = t_s - self.t_s
        r = self.range_m + self.rate_mps * max(dt, 0.0)
        nu = z - r
        self.t_s = t_s
        n = self.count + 1
        m = self.count  # readings behind the prediction
        s = self.innovation_var
        if m >= 2:
            s = max(s, self.noise_var * (1.0 + (4 * m + 2) / (m * (m - 1))))
        if self.gate2 > 0.0 and m >= 2 and nu * nu > self.gate2 * s:
            self.range_m = r
            self.rejected += 1
            self.rejects_in_row += 1
            if self.rejects_in_row >= MAX_REJECTS:
                self.range_m, self.rejects_in_row = z, 0
            return False
        alpha, beta = self.alpha, self.beta
        if n * (n + 1) * alpha < 2 * (2 * n - 1):  # the start-up gains are still the larger
            alpha, beta = 2.0 * (2 * n - 1) / (n * (n + 1)), 6.0 / (n * (n + 1))
            self.count = n
        self.range_m = r + alpha * nu
        self.rate_mps += beta / (dt if dt > 0.0 else self.period_s) * nu
        self.rejects_in_row = 0
        return True
