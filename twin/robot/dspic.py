"""The ``E`` reading as the Khepera IV's motor controller (dsPic) computes it.

libkhepera's ``kh4_get_speed`` returns the dsPic's speed register: every ``PERIOD_S`` (10 ms,
``KH4_TIME_BTWN``) the dsPic latches its encoder counters and stores the difference to the last
latch, in pulses per 10 ms (one pulse = ``PULSE_M`` = 0.006781 mm, ``KH4_PULSE_TO_MM``, so one
speed unit = 0.6781 mm/s). A reading is therefore

    E(t) = N(t_k) - N(t_k - PERIOD_S),   t_k = the last latch at or before t,

with N(t) = floor(s(t) / PULSE_M) the encoder count of the rim distance s(t) [m]: an integer,
about +-1 unit of jitter from the counters' quantisation, and the *mean* speed over a 10 ms
window that ended up to 10 ms before the request. Over a uniform latch phase the window's centre
is on average ``MEAN_AGE_S`` = 10 ms old: the replay's model of ``E`` is the rim speed at
t - MEAN_AGE_S (``twin.fit.replay_sim``).

The latch phase is the dsPic's own clock, unknown to the PC. A lab loop that asks for ``E`` on a
fixed grid (every tick) meets the latches at a nearly fixed phase, so the age of its readings is
one unknown constant in [5, 15] ms, not 10 ms: the wheel readings then fix the command latency
plus that age, the MoCap the command latency plus the MoCap latency, and no lab data split the
three. A fit therefore knows the latencies at best to ``AGE_SD_S`` = 10 ms / sqrt(12) = 2.9 ms
(the sd of a uniform age), whatever its statistics say (``twin.fit.calibrate``).

``DsPicSpeedCounter`` is that register for the stand-in robot: fed the rim speeds as the physics
advances (``observe``), it integrates s(t) by the trapezoid rule and answers ``read(t)``; its
latch phase [s] is given (``twin serve`` draws it from the scenario's seed).
"""

from __future__ import annotations

import math
from collections import deque

PERIOD_S = 0.01
"""The dsPic's speed period [s]: libkhepera ``KH4_TIME_BTWN`` 10 ms."""

PULSE_M = 6.781e-6
"""One encoder pulse of rim travel [m]: libkhepera ``KH4_PULSE_TO_MM 0.006781``."""

MEAN_AGE_S = PERIOD_S
"""Mean age of the centre of the window a reading averages over [s]: half a period (the
window's own half-width) plus half a period (the mean time since the last latch)."""

AGE_SD_S = PERIOD_S / math.sqrt(12.0)
"""Standard deviation of the unknown age of phase-locked readings around MEAN_AGE_S [s]."""

HISTORY_S = 0.1
"""How much rim-distance history the counter keeps [s] (a latch needs the last two periods)."""


def count(distance_m: float) -> int:
    """Encoder count N of a rim distance [m]: floor(s / PULSE_M)."""
    return math.floor(distance_m / PULSE_M)


def reading(distance_now_m: float, distance_before_m: float) -> int:
    """Speed register from the rim distances at a latch and one period before [units]."""
    return count(distance_now_m) - count(distance_before_m)


class _Wheel:
    """Rim distance s(t) of one wheel, integrated from rim speed samples (trapezoid)."""

    def __init__(self) -> None:
        self.samples: deque[tuple[float, float, float]] = deque()  # (t, speed, s)

    def observe(self, t_s: float, speed_mps: float) -> None:
        if self.samples:
            t0, v0, s0 = self.samples[-1]
            if t_s <= t0:
                return
            self.samples.append((t_s, speed_mps, s0 + 0.5 * (v0 + speed_mps) * (t_s - t0)))
        else:
            self.samples.append((t_s, speed_mps, 0.0))
        while len(self.samples) > 2 and self.samples[1][0] < t_s - HISTORY_S:
            self.samples.popleft()

    def distance(self, t_s: float) -> float:
        """s(t) [m], integrating the speed linearly between samples; held outside them."""
        samples = self.samples
        if t_s <= samples[0][0]:
            return samples[0][2]
        for (ta, va, sa), (tb, vb, _) in zip(samples, list(samples)[1:], strict=False):
            if ta <= t_s <= tb:
                u = t_s - ta
                slope = (vb - va) / (tb - ta)
                return sa + va * u + 0.5 * slope * u * u
        t_last, v_last, s_last = samples[-1]
        return s_last + v_last * (t_s - t_last)


class DsPicSpeedCounter:
    """The dsPic's speed register for a simulated robot. Times on the simulation's clock [s];
    latches at ``phase_s`` + whole multiples of ``PERIOD_S`` (0 <= phase_s < PERIOD_S)."""

    def __init__(self, phase_s: float = 0.0) -> None:
        if not 0.0 <= phase_s < PERIOD_S:
            raise ValueError(f"phase_s = {phase_s!r}: must be in [0, {PERIOD_S}) s")
        self.phase_s = float(phase_s)
        self._wheels = (_Wheel(), _Wheel())

    def observe(self, t_s: float, left_mps: float, right_mps: float) -> None:
        """The rim speeds [m/s] (encoder speeds: joint rate x nominal radius) at t [s]."""
        self._wheels[0].observe(t_s, left_mps)
        self._wheels[1].observe(t_s, right_mps)

    def read(self, t_s: float) -> tuple[int, int]:
        """The register at t [s]: the pulse counts of the last complete period [units]."""
        if not self._wheels[0].samples:
            return 0, 0
        latch = self.phase_s + math.floor((t_s - self.phase_s) / PERIOD_S + 1e-9) * PERIOD_S
        return tuple(reading(w.distance(latch), w.distance(latch - PERIOD_S))
                     for w in self._wheels)  # type: ignore[return-value]
