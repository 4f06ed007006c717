"""A constant-velocity Kalman filter on range: range and range-rate from noisy range readings.

State x = [r, rdot] [m, m/s]; between readings t_{n-1} -> t_n (dt = t_n - t_{n-1} [s]):

    x^- = F x,  F = [[1, dt], [0, 1]],
    P^- = F P F^T + Q,  Q = sigma_a^2 G G^T,  G = [dt^2 / 2, dt]^T

(the discrete white-noise acceleration model: the range acceleration is constant over each
interval, of standard deviation ``accel_std_mps2``), and the reading z = r + w, w ~ N(0, sigma^2):

    nu = z - r^-,  S = P^-_11 + sigma^2,  K = P^-_{:,1} / S,  x = x^- + K nu,  P = (I - K H) P^-.

Gate: a reading with nu^2 > g^2 S is an outlier and is not used (the state is only predicted);
after ``MAX_REJECTS`` rejections in a row the filter restarts its range from the reading (the
range really moved). The first reading starts it at r = z, rdot = 0, P = diag(sigma^2, V^2)
(|rdot| <= V for a robot at speed V).
"""

from __future__ import annotations

import math

MAX_REJECTS = 5
"""Consecutive gated readings after which a filter believes the range and restarts from it."""


class ConstantVelocityKalman:
    """The filter of the module docstring, in plain floats (it runs once per reading).

    Args:
        noise_std_m: range noise sigma [m], > 0.
        accel_std_mps2: range-acceleration std sigma_a [m/s^2], > 0.
        rate_std_mps: prior std of the range-rate at the first reading [m/s] (the speed V).
        gate_sigma: innovation gate g [std]; 0 turns gating off.
    """

    def __init__(
        self, noise_std_m: float, accel_std_mps2: float, rate_std_mps: float, gate_sigma: float
    ) -> None:
        self.r_var = noise_std_m * noise_std_m
        self.q = accel_std_mps2 * accel_std_mps2
        self.rate_var = rate_std_mps * rate_std_mps
        self.gate2 = gate_sigma * gate_sigma
        self.rejected = 0
        self.reset()

    def reset(self) -> None:
        """Forget the state: the next reading starts the filter again."""
        self.started = False
        self.t_s = math.nan
        self.range_m = math.nan
        self.rate_mps = 0.0
        self.p11 = self.p12 = self.p22 = math.nan
        self.rejects_in_row = 0

    def _start(self, t_s: float, z: float, rate_mps: float) -> None:
        self.started, self.t_s, self.range_m, self.rate_mps = True, t_s, z, rate_mps
        self.p11, self.p12, self.p22 = self.r_var, 0.0, self.rate_var
        self.rejects_in_row = 0

    def step(self, t_s: float, z: float) -> bool:
        """Reading z [m] taken at t_s [s]; returns whether it was used (False: gated out)."""
        if not self.started:
            self._start(t_s, z, 0.0)
            return True
        dt = max(t_s - self.t_s, 0.0)
        r = self.range_m + self.rate_mps * dt
        dt2 = dt * dt
        q = self.q
        p11 = self.p11 + 2.0 * dt * self.p12 + dt2 * self.p22 + q * dt2 * dt2 / 4.0
        p12 = self.p12 + dt * self.p22 + q * dt2 * dt / 2.0
        p22 = self.p22 + q * dt2
        nu = z - r
        s = p11 + self.r_var
        self.t_s = t_s
        if self.gate2 > 0.0 and nu * nu > self.gate2 * s:
            self.range_m, self.p11, self.p12, self.p22 = r, p11, p12, p22
            self.rejected += 1
            self.rejects_in_row += 1
            if self.rejects_in_row >= MAX_REJECTS:
                self._start(t_s, z, self.rate_mps)
            return False
        k1, k2 = p11 / s, p12 / s
        self.range_m = r + k1 * nu
        self.rate_mps += k2 * nu
        self.p11, self.p12, self.p22 = (1.0 - k1) * p11, (1.0 - k1) * p12, p22 - k2 * p12
        self.rejects_in_row = 0
        return True
