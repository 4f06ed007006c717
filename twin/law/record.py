"""The values a law sees and returns: ``Measurement``, ``LawContext``, ``LawResult``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, NamedTuple

from twin.control.circles import Circles

NO_DIAGNOSTICS: Mapping[str, float] = MappingProxyType({})


class Neighbour(NamedTuple):
    """Another robot of the fleet as this robot's law may read it (``[fleet] neighbour_ranges``,
    docs/fleet.md): a shared measurement, not this robot's own sensing.

    name: the other robot's name. distance_m: centre distance from this robot to it [m], from
    the newest MoCap frame in which both bodies are tracked (NaN before one). range_m: the other
    robot's range to the target as its own controller last measured it [m] (NaN before its first).
    time_s: that frame's capture time [s, controller clock offline] (NaN before one).
    """

    name: str
    distance_m: float
    range_m: float
    time_s: float


class Measurement(NamedTuple):
    """What the controller knows at a tick with a new valid MoCap frame (a frozen record).

    t_s: controller time of the tick [s].
    period_s: time since the previous controller tick [s] (NaN at the first tick).
    range_m: the range r the estimator gives the law [m]: the newest measured range with the
        Euler kinds, a filter's estimate predicted to the tick with a filter (docs/laws.md).
    range_rate_mps: the range-rate estimate [m/s]: (r(K) - r(K-1)) / T with the Euler kinds,
        the filter's with a filter; 0 at the first reading after a reset.
    bearing_rad: measured bearing theta in [0, 2 pi) [rad]; NaN unless
        ``controller.bearing_source = "true"``.
    speed_mps: the robot's forward speed V [m/s].
    circles: desired_m, auxiliary_m, safety_m [m].
    direction: "cw" or "ccw".
    params: the scenario's ``[controller.params]`` table (read-only).
    reading_time_s: capture stamp of the newest range reading that ``range_m`` and
        ``range_rate_mps`` are built from [s]: the MoCap frame's or the radio reading's. On the
        controller's clock offline and for radio readings; in the lab with range from MoCap it
        is QTM's frame timestamp, on QTM's own clock. NaN when built without one.
    reading_arrival_s: when that reading reached the controller [s, controller clock], so
        t_s - reading_arrival_s is how long it has waited (NaN when built without one).
    neighbours: the fleet's other robots (``Neighbour``, file order), where the scenario
        shares them (``[fleet] neighbour_ranges = true``); empty otherwise and for one robot.
    These three are last so that positional construction with the first nine fields keeps
    working.
    """

    t_s: float
    period_s: float
    range_m: float
    range_rate_mps: float
    bearing_rad: float
    speed_mps: float
    circles: Circles
    direction: str
    params: Mapping[str, Any]
    reading_time_s: float = math.nan
    reading_arrival_s: float = math.nan
    neighbours: tuple[Neighbour, ...] = ()


@dataclass(frozen=True)
class LawContext:
    """What a class law is built with besides its params (fixed for the run).

    circles: the three radii [m]; speed_mps: V [m/s]; direction: "cw" | "ccw";
    rate_hz: controller rate [Hz]; bearing_source: "range_only" | "true"; seed: the run's seed
    (a law that draws random numbers must seed them from it, or runs are not repeatable).
    """

    circles: Circles
    speed_mps: float
    direction: str
    rate_hz: float
    bearing_source: str
    seed: int


class LawResult(NamedTuple):
    """A law's output when it reports more than the turn rate.

    turn_rate_radps: Omega [rad/s], positive anticlockwise (finite).
    diagnostics: named values, one per name the law declares in ``diagnostics``; each becomes
        the float64 trace column ``law_<name>``.
    eta, inside_aux, barrier_breach: fill the trace's own ``eta``, ``inside_aux`` and
        ``barrier_breach`` columns (the built-in laws use them); by default NaN, measured
        r < r_a, and False.
    """

    turn_rate_radps: float
    diagnostics: Mapping[str, float] = NO_DIAGNOSTICS
    eta: float = math.nan
    inside_aux: bool | None = None
    barrier_breach: bool = False
