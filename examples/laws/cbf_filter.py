"""A control-barrier-function safety filter on the range over a nominal circumnavigation law.

Nominal law: Cao et al.'s baseline (eq. control_old of the paper, ``twin.control.cao``), which has
no safety guarantee. Filter: a second-order (high-order) CBF on h(r) = r - r_s - margin, whose
relative degree to Omega is two (rdot = -V cos theta; r'' = V sin theta (Omega + V sin theta / r)).
With psi1 = rdot + alpha1 h, keeping psi1' + alpha2 psi1 >= 0 needs, in the clockwise frame
(theta in (0, pi), where sin theta = sqrt(V^2 - rdot^2) / V = s > 0, as the paper's range-only
form assumes):

    Omega_cw >= L = -V s / r - [(alpha1 + alpha2) rdot + alpha1 alpha2 h] / (V s)

so the filter is Omega_cw = max(Omega_nominal_cw, L), clipped to +-omega_max; where s < s_min
(heading straight at or away from the target, no authority over r'') the bound is L = omega_max
when approaching. CCW is the mirror image (Omega -> -Omega, r and rdot unchanged).
It uses range and range rate only. The guarantee holds for the continuous-time model with exact
rdot and no clip; the twin measures where noise, sampling and the clip break it (README.md).

params: alpha1, alpha2 [1/s], margin_m [m], omega_max_radps [rad/s], s_min [-].
Diagnostics: ``h`` [m], ``bound_radps`` (L, cw frame), ``nominal_radps``, ``active`` (1 when the
filter changed the nominal command).
The module offers ``certify(scenario)``: the wheel-speed bound of omega_max on a Khepera IV.
"""

from __future__ import annotations

import math

from twin.control.cao import cao_turn_rate

DEFAULTS = {"alpha1": 1.0, "alpha2": 2.0, "margin_m": 0.05, "omega_max_radps": 3.0,
            "s_min": 0.05}


def _params(params):
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    p = {**DEFAULTS, **params}
    for key, value in p.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise ValueError(f"{key} = {value!r} must be a number > 0")
    return p


class CBFFilter:
    diagnostics = ("h", "bound_radps", "nominal_radps", "active")

    def __init__(self, params, context):
        p = _params(params)
        self.alpha1, self.alpha2 = float(p["alpha1"]), float(p["alpha2"])
        self.margin, self.omega_max = float(p["margin_m"]), float(p["omega_max_radps"])
        self.s_min = float(p["s_min"])
        self.context = context
        self.sign = 1.0 if context.direction == "cw" else -1.0

    def reset(self):
        """No state."""

    def __call__(self, m):
        c, V = self.context, m.speed_mps
        r, rdot = m.range_m, max(-V, min(V, m.range_rate_mps))
        nominal = float(cao_turn_rate(r, rdot, c.circles, V, c.direction).turn_rate_radps)
        h = r - m.circles.safety_m - self.margin
        s = math.sqrt(max(V * V - rdot * rdot, 0.0)) / V
        if s >= self.s_min:
            bound = -V * s / r - ((self.alpha1 + self.alpha2) * rdot
                                  + self.alpha1 * self.alpha2 * h) / (V * s)
        else:
            bound = self.omega_max if rdot < 0 else -self.omega_max
        cw = self.sign * nominal
        out = max(-self.omega_max, min(self.omega_max, max(cw, bound)))
        return self.sign * out, {"h": h, "bound_radps": bound, "nominal_radps": nominal,
                                 "active": float(out != cw)}


def certify(scenario):
    """Not a safety proof: whether omega_max keeps both wheels within the Khepera's limit."""
    from twin.robot.hardware import MAX_WHEEL_SPEED_MPS, WHEEL_BASE_M

    p = _params(scenario.controller.params)
    V = scenario.robot.speed_mps
    wheel = V + 0.5 * p["omega_max_radps"] * WHEEL_BASE_M
    reasons = [
        "no proof under sampling, noise and the omega clip: the CBF condition holds only for "
        "the continuous-time model with exact range rate (see examples/laws/README.md)"
    ]
    if wheel > MAX_WHEEL_SPEED_MPS:
        reasons.append(f"wheel bound {wheel:.4f} m/s > limit {MAX_WHEEL_SPEED_MPS:.4f} m/s")
    return {"certified": False, "wheel_bound_mps": wheel,
            "wheel_limit_mps": MAX_WHEEL_SPEED_MPS, "reasons": reasons}
