"""A priority lane rule that keeps several robots on the BLF law apart (law "blf_spaced").

The paper's law knows one robot. Several robots at one speed V that settle onto the same circle
C_d keep the phase differences they arrive with (on r = r_d every robot turns at V / r_d), so
two that arrive at one place touch and stay in contact. The rule below uses one shared
measurement (docs/fleet.md): for each neighbour j its centre distance d_j [m] (from the MoCap
frame) and its own range to the target r_j [m] (as its controller last measured it).

Notation: own range r [m], speed V [m/s], the circles (r_d, r_a, r_s) [m], the BLF law's
``blf.BLFParams`` P, and three parameters: n > 0 the near distance [m], l > 0 the lane width
[m], h >= 0 the hold time [s]. A neighbour is *near* when d_j < n; it *has priority* over this
robot when r_j < r (the robot nearer the target keeps its circle; on equal ranges, a
measure-zero event with measured ranges, both yield). A neighbour whose distance or range is
not yet known (NaN) is neither. The robot *yields* at a tick when some near neighbour has
priority. The state is (out, clear_since):

    in lane C_d:  out = false;  -> out  at a tick that yields
    outer lane:   out = true;   at a tick that yields: clear_since = NaN (stay out)
                                at one that does not: clear_since = t (the first such tick),
                                and back to C_d once t - clear_since >= h

So the robot returns hold_s after the last tick on which a near neighbour was nearer the target
than it: after the neighbour is gone, or after the neighbour itself moved out past it (two robots
that both yielded, e.g. pushed apart in contact, do not stay side by side on the outer lane: the
inner one goes back).

    Omega = f(r, rdot; P)                        in lane C_d (the paper's law, ``blf``)
          = f(r, rdot; P with r_d -> r_d + l)    in the outer lane

Only the desired radius changes: r_a and r_s (and with them the law's "Omega = 0 inside C_a")
stay, so the outer lane is the BLF law about the circle r_d + l with the same auxiliary circle.

Why it separates them: on C_d a robot turns at V / r_d, on the outer lane at V / (r_d + l), so
the yielding robot falls behind its neighbour at (V / r_d - V / (r_d + l)) rad/s (0.12 rad/s at
the paper's V = 0.6 m/s, r_d = 1 m, l = 0.25 m) until they are n apart, and for h more seconds;
it then returns to C_d that much behind (the rule needs no bearing to the neighbour). What it does
not give: a guarantee. The outer lane breaks Assumption 1 (ii) (r_d + l < r_s + r_a fails for the
defaults), so the paper's certificate does not cover it; two robots that meet head-on faster than
the yielding one can turn out may still touch; with three or more robots a yielding robot can meet
another on the outer lane (both then judge by range again). The measured rates are in
docs/fleet-finding.md.

Without neighbours (``[fleet] neighbour_ranges = false``, or one robot) the rule never leaves C_d
and the law is the paper's law, float for float.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from twin.control.blf import BLFParams
from twin.control.circles import Circles
from twin.control.inputs import ParameterError

DEFAULT_NEAR_M = 0.4
"""Default n [m]: about three body diameters (0.14 m); at 2 V = 1.2 m/s closing speed the rule
has 0.2 s before two centres are 0.14 m apart."""
DEFAULT_LANE_M = 0.25
"""Default l [m]: the outer lane at r_d + 0.25 m passes a robot on C_d 0.11 m clear of its shell."""
DEFAULT_HOLD_S = 3.0
"""Default h [s]: 3 s more on the outer lane once clear adds 0.36 rad (0.35 m on C_d) of phase
at the paper's V and r_d."""


@dataclass(frozen=True)
class SpacingParams:
    """The lane rule's parameters (module docstring): the BLF law's, near_m = n [m] > 0,
    lane_m = l [m] > 0, hold_s = h [s] >= 0. ``ParameterError`` names the bad one."""

    blf: BLFParams
    near_m: float = DEFAULT_NEAR_M
    lane_m: float = DEFAULT_LANE_M
    hold_s: float = DEFAULT_HOLD_S
    outer: BLFParams = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for key, value, low in (("near_m", self.near_m, 0.0), ("lane_m", self.lane_m, 0.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= low:
                raise ParameterError(key, value, "must be a finite number > 0")
        hold = self.hold_s
        if isinstance(hold, bool) or not isinstance(hold, (int, float)) \
                or not math.isfinite(hold) or hold < 0:
            raise ParameterError("hold_s", hold, "must be a finite number >= 0")
        c = self.blf.circles
        lane = Circles(c.desired_m + self.lane_m, c.auxiliary_m, c.safety_m)
        object.__setattr__(self, "outer", replace(self.blf, circles=lane))


class LaneState(NamedTuple):
    """out: on the outer lane; clear_since_s: the first tick since the robot last yielded [s]
    (NaN at a tick that yields, and in lane C_d)."""

    out: bool
    clear_since_s: float


IN_LANE = LaneState(False, math.nan)
"""The rule's start: on C_d."""


class NeighbourReading(NamedTuple):
    """One neighbour as the rule reads it: centre distance d_j [m], its range r_j [m]."""

    distance_m: float
    range_m: float


def nearest(neighbours: Iterable[NeighbourReading]) -> float:
    """The smallest known centre distance [m] (NaN without one)."""
    known = [n.distance_m for n in neighbours if not math.isnan(n.distance_m)]
    return min(known) if known else math.nan


def step_lane(state: LaneState, t_s: float, range_m: float,
              neighbours: Iterable[NeighbourReading], p: SpacingParams) -> LaneState:
    """The lane state after a tick at time ``t_s`` [s] with own range ``range_m`` [m] (module
    docstring). NaN distances or ranges make a neighbour unknown (neither near nor priority)."""
    yields = any(n.distance_m < p.near_m and n.range_m <= range_m  # NaN compares false
                 for n in neighbours)
    if yields:
        return LaneState(True, math.nan)
    if not state.out:
        return state
    since = t_s if math.isnan(state.clear_since_s) else state.clear_since_s
    if t_s - since >= p.hold_s:
        return IN_LANE
    return LaneState(True, since)


def lane_params(state: LaneState, p: SpacingParams) -> BLFParams:
    """The BLF parameters of the lane the robot is in: r_d (C_d) or r_d + l (outer)."""
    return p.outer if state.out else p.blf
