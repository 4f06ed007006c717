"""Rates with their uncertainty: a count k of n runs and its 95 % Wilson score interval.

For k successes in n independent runs with rate p, the Wilson score interval at z (1.96 for
95 %) is

    centre = (k + z^2 / 2) / (n + z^2),
    half   = z / (n + z^2) * sqrt(k (n - k) / n + z^2 / 4),
    [low, high] = [centre - half, centre + half],

which stays inside [0, 1] and is not empty at k = 0 or k = n (where the normal approximation
gives a zero-width interval). With n = 0 the rate is undefined and the interval is [0, 1].
Pure functions, no I/O; every rate in report.md, sweep.json and the figures comes from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

Z_95 = 1.959963984540054
"""The standard normal quantile at 0.975 (two-sided 95 %)."""


@dataclass(frozen=True)
class Rate:
    """``count`` of ``runs`` and the 95 % Wilson interval [``low``, ``high``] of the rate."""

    count: int
    runs: int
    low: float
    high: float

    @property
    def rate(self) -> float:
        """count / runs (NaN when there is no run)."""
        return self.count / self.runs if self.runs else math.nan

    def as_dict(self) -> dict[str, Any]:
        """The JSON form: count, runs, rate (None without runs), ci95 [low, high]."""
        return {"count": self.count, "runs": self.runs,
                "rate": None if not self.runs else self.rate, "ci95": [self.low, self.high],
                "interval": "Wilson score, 95 %"}

    def short(self) -> str:
        """``25 %, 95 % CI 9-53 %`` (the rate and its interval, for text that gives the count);
        ``no run`` without runs."""
        if not self.runs:
            return "no run"
        return f"{_percent(self.rate)}, 95 % CI {_percent(self.low, sign=False)}-" \
            f"{_percent(self.high)}"

    def text(self) -> str:
        """``3/12 = 25 % (95 % CI 9-53 %)``; ``0/0 (no run)``."""
        if not self.runs:
            return "0/0 (no run)"
        return (f"{self.count}/{self.runs} = {_percent(self.rate)} "
                f"(95 % CI {_percent(self.low, sign=False)}-{_percent(self.high)})")


def wilson(count: int, runs: int, z: float = Z_95) -> Rate:
    """The Wilson score interval of ``count`` successes in ``runs`` trials (module docstring).

    Raises ``ValueError`` unless 0 <= count <= runs (integers) and z > 0."""
    if isinstance(count, bool) or isinstance(runs, bool) or int(count) != count \
            or int(runs) != runs:
        raise ValueError(f"wilson({count!r}, {runs!r}): counts must be integers")
    count, runs = int(count), int(runs)
    if not 0 <= count <= runs:
        raise ValueError(f"wilson({count}, {runs}): need 0 <= count <= runs")
    if not z > 0:
        raise ValueError(f"wilson: z = {z!r} must be > 0")
    if runs == 0:
        return Rate(0, 0, 0.0, 1.0)
    z2 = z * z
    centre = (count + z2 / 2.0) / (runs + z2)
    half = z / (runs + z2) * math.sqrt(count * (runs - count) / runs + z2 / 4.0)
    low = 0.0 if count == 0 else max(0.0, centre - half)
    high = 1.0 if count == runs else min(1.0, centre + half)
    return Rate(count, runs, low, high)


def _percent(value: float, sign: bool = True) -> str:
    """A fraction as a percentage with two significant digits (0.0532 -> '5.3 %')."""
    pct = 100.0 * value
    text = f"{pct:.2g}" if 0 < pct < 10 else f"{pct:.0f}"
    return f"{text} %" if sign else text
