"""A ranging radio (two-way-ranging UWB and the like): noisy, biased, outlier-prone, lossy range.

Reading n is taken at ``n * period`` and reaches the controller ``latency`` later:

    z_n = (1 + scale_error) r(t_n) + bias + w_n + o_n,   w_n ~ N(0, noise_std^2),
    o_n = e_n with probability outlier_probability (else 0),   e_n ~ Exp(mean = outlier_mean),

clipped at 0 (a radio never reports a negative range); with probability ``loss_probability`` the
reply is lost and there is no reading. ``o_n`` is a positive excess, as non-line-of-sight
readings are (the first path is blocked and the radio times a longer one).

Every draw is made up front from the seed handed in, in a fixed order (noise, outlier
flags, outlier sizes, losses; each from its own child of that seed sequence), so
reading n is the same whichever readings are used, and turning outliers on leaves the noise of
every reading unchanged.

``RangeFeed`` carries readings to the controller: the offline loop captures them at their own
instants from the true range (``capture``); the lab runner emulates the radio on the measured
MoCap range (``emulate=True``: each reading is taken from the newest measured range when the
controller next looks).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from twin.units import NS_PER_S

SOURCES = ("mocap", "radio")


@dataclass(frozen=True)
class RangingConfig:
    """Where range comes from: ``source`` "mocap" (range from the MoCap pose) or "radio".

    The rest describes the radio (unused with "mocap"): reading rate [Hz], latency [s], Gaussian
    noise [m], constant bias [m], range-proportional bias [-], outlier probability [-] and
    mean outlier excess [m], probability that a reply is lost [-], and the radio silence
    after which the controller's watchdog stops the wheels, ``stale_after_s`` [s] (by default
    1 s, or 5 reading periods for a radio slower than 5 Hz).
    """

    source: str = "mocap"
    rate_hz: float = 50.0
    latency_s: float = 0.005
    noise_std_m: float = 0.05
    bias_m: float = 0.0
    scale_error: float = 0.0
    outlier_probability: float = 0.0
    outlier_mean_m: float = 0.3
    loss_probability: float = 0.0
    stale_after_s: float = 1.0

    @property
    def radio(self) -> bool:
        return self.source == "radio"

    @property
    def period_ns(self) -> int:
        return round(NS_PER_S / self.rate_hz)


class RangeReading(NamedTuple):
    """One radio reading: number, capture and arrival time [ns], range [m]."""

    number: int
    capture_ns: int
    arrival_ns: int
    range_m: float


class RadioRanging:
    """The radio's readings of a true range, drawn up front for ``duration_ns``.

    Args:
        config: the radio (``source`` must be "radio").
        duration_ns: the run's length; readings cover it and one period beyond [ns].
        seed: the radio's seed sequence; the four draw streams are its children 0-3 (derived
            without spawning, so the same seed always gives the same readings).
    """

    def __init__(
        self, config: RangingConfig, duration_ns: int, seed: np.random.SeedSequence
    ) -> None:
        self.config = config
        self.period_ns = config.period_ns
        self.latency_ns = round(config.latency_s * NS_PER_S)
        self.count = duration_ns // self.period_ns + 2
        noise, flag, size, loss = (
            np.random.default_rng(
                np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, i))
            )
            for i in range(4)
        )
        n = self.count
        self._noise = noise.standard_normal(n) * config.noise_std_m
        self._outlier = flag.random(n) < config.outlier_probability
        self._excess = np.where(self._outlier, size.exponential(1.0, n) * config.outlier_mean_m, 0)
        self._lost = loss.random(n) < config.loss_probability
        self._offset = (self._noise + self._excess + config.bias_m).tolist()
        self._lost_list: list[bool] = self._lost.tolist()
        self._gain = 1.0 + config.scale_error

    @property
    def outlier_mask(self) -> np.ndarray:
        """Which readings carry an outlier excess (read-only)."""
        view = self._outlier.view()
        view.flags.writeable = False
        return view

    @property
    def lost_mask(self) -> np.ndarray:
        """Which replies are lost (read-only)."""
        view = self._lost.view()
        view.flags.writeable = False
        return view

    def capture_ns(self, n: int) -> int:
        """When reading n is taken [ns]."""
        return n * self.period_ns

    def capture_times_ns(self, duration_ns: int) -> np.ndarray:
        """Capture times of the readings taken before ``duration_ns`` [ns], int64."""
        count = min(self.count, -(-duration_ns // self.period_ns))
        return np.arange(count, dtype=np.int64) * self.period_ns

    def measure(self, n: int, true_range_m: float) -> RangeReading | None:
        """Reading n of the true range r(t_n) [m], or None when its reply is lost."""
        if self._lost_list[n]:
            return None
        z = self._gain * true_range_m + self._offset[n]
        capture = n * self.period_ns
        return RangeReading(n, capture, capture + self.latency_ns, z if z > 0.0 else 0.0)


class RangeFeed:
    """Readings on their way to the controller, delivered once they have arrived.

    Args:
        sensor: the radio.
        emulate: take each reading from the measured range passed to ``take`` (the lab: the
            radio model applied to the MoCap range) instead of from ``capture`` calls.
    """

    def __init__(self, sensor: RadioRanging, emulate: bool = False) -> None:
        self.sensor = sensor
        self.emulate = emulate
        self._pending: deque[RangeReading] = deque()
        self._next = 0  # the next reading number to take (emulation)

    def capture(self, n: int, true_range_m: float) -> None:
        """Reading n, taken now from the true range [m] (the offline loop, at t_n)."""
        reading = self.sensor.measure(n, true_range_m)
        if reading is not None:
            self._pending.append(reading)

    def take(self, now_ns: int, measured_range_m: float = math.nan) -> list[RangeReading]:
        """The readings that have arrived by ``now_ns``, oldest first (removed from the feed).

        With ``emulate``, the readings due by ``now_ns`` are first taken from
        ``measured_range_m`` [m], the newest range the lab measured.
        """
        if self.emulate and math.isfinite(measured_range_m):
            sensor = self.sensor
            while self._next < sensor.count and self._next * sensor.period_ns <= now_ns:
                self.capture(self._next, measured_range_m)
                self._next += 1
        pending, out = self._pending, []
        while pending and pending[0].arrival_ns <= now_ns:
            out.append(pending.popleft())
        return out
