"""What a turn-rate law of the paper returns: ``LawOutput``."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

NP_TRUE, NP_FALSE = np.True_, np.False_
"""The flags a scalar ``LawOutput`` carries: numpy booleans, as the array path gives."""


class LawOutput(NamedTuple):
    """What a turn-rate law returns (scalars for scalar input, arrays for array input).

    turn_rate_radps: Omega [rad/s], positive anticlockwise.
    eta: eta(r, theta) in the law's clockwise frame [-]; NaN inside C_a and for the Cao law.
    inside_aux: r < r_a (the law output is 0 there).
    barrier_breach: the floor replaced delta^2 - eta^2 (always False for Cao and inside C_a).
    range_rate_clipped: |rdot| > V was clipped to +-V (always False for the true-bearing forms).
    """

    turn_rate_radps: Any
    eta: Any
    inside_aux: Any
    barrier_breach: Any
    range_rate_clipped: Any
