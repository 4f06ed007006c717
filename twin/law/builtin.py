"""The built-in laws written against the law interface: the paper's ``BLFLaw`` and ``CaoLaw``,
``RobustBLFLaw`` (the BLF law with a chord guard, docs/robust-law.md) and ``SpacedBLFLaw`` (the
BLF law with a lane rule that keeps several robots apart, docs/fleet-finding.md).

Both are classes ``Law(params, context)``; with ``bearing_source = "true"`` they use the measured
bearing, else range and range-rate only. They return ``LawResult`` with the trace's own ``eta``,
``inside_aux`` and ``barrier_breach`` filled, and no extra diagnostics. The controller calls them
as it calls any law (``BoundLaw.evaluate``); the compiled loop mirrors ``BLFLaw``'s range-only
form.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from twin.control.blf import DEFAULT_BARRIER_FLOOR, BLFParams, blf_range_only_scalar, blf_turn_rate
from twin.control.blf_robust import (
    ARMED,
    RobustBLFParams,
    robust_range_only_scalar,
    robust_true_bearing_scalar,
)
from twin.control.cao import cao_turn_rate, cao_turn_rate_from_bearing
from twin.control.inputs import ParameterError
from twin.control.spacing import (
    IN_LANE,
    NeighbourReading,
    SpacingParams,
    lane_params,
    nearest,
    step_lane,
)
from twin.law.record import NO_DIAGNOSTICS, LawContext, LawResult, Measurement

_new = tuple.__new__
"""``_new(LawResult, fields)`` builds the named tuple in C (the BLF law runs every tick)."""


def _result(out: Any) -> LawResult:
    return LawResult(float(out.turn_rate_radps), NO_DIAGNOSTICS, float(out.eta),
                     bool(out.inside_aux), bool(out.barrier_breach))


class BLFLaw:
    """The BLF law (eq. control_new); params: delta [-], kappa [rad/s] (``controller.delta``,
    ``controller.kappa``) and, optionally, barrier_floor [-] (``controller.barrier_floor``;
    absent: ``DEFAULT_BARRIER_FLOOR``)."""

    diagnostics = ()

    def __init__(self, params: Mapping[str, Any], context: LawContext) -> None:
        self.params = BLFParams(context.circles, context.speed_mps, params["delta"],
                                params["kappa"], context.direction,
                                params.get("barrier_floor", DEFAULT_BARRIER_FLOOR))
        self.use_bearing = context.bearing_source == "true"

    def reset(self) -> None:
        """The law has no state."""

    def __call__(self, m: Measurement) -> LawResult:
        if self.use_bearing:
            return _result(blf_turn_rate(m.range_m, m.bearing_rad, self.params))
        omega, eta, inside, breach = blf_range_only_scalar(m.range_m, m.range_rate_mps,
                                                           self.params)
        return _new(LawResult, (omega, NO_DIAGNOSTICS, eta, inside, breach))


class CaoLaw:
    """Cao et al.'s baseline (eq. control_old); no params."""

    diagnostics = ()

    def __init__(self, params: Mapping[str, Any], context: LawContext) -> None:
        self.context = context
        self.use_bearing = context.bearing_source == "true"

    def reset(self) -> None:
        """The law has no state."""

    def __call__(self, m: Measurement) -> LawResult:
        c = self.context
        if self.use_bearing:
            out = cao_turn_rate_from_bearing(m.range_m, m.bearing_rad, c.circles, c.speed_mps,
                                             c.direction)
        else:
            out = cao_turn_rate(m.range_m, m.range_rate_mps, c.circles, c.speed_mps, c.direction)
        return _result(out)


ROBUST_PARAM_KEYS = ("range_error_m", "rdot_error_mps", "guard_turn_rate_radps", "guard_margin_m")
"""The optional ``[controller.params]`` of ``"blf_robust"`` (defaults in ``control.blf_robust``)."""


class RobustBLFLaw:
    """The BLF law with a chord guard inside C_a (``control.blf_robust``); params: delta [-],
    kappa [rad/s] (``controller.delta``, ``controller.kappa``), barrier_floor [-]
    (``controller.barrier_floor``, optional) and the optional ``ROBUST_PARAM_KEYS`` of
    ``[controller.params]``. Diagnostics: ``guard`` (1 while the guard turns, else 0) and
    ``chord_lo_m`` (p_lo [m])."""

    diagnostics = ("guard", "chord_lo_m")

    def __init__(self, params: Mapping[str, Any], context: LawContext) -> None:
        self.params = _extended_params(RobustBLFParams, ROBUST_PARAM_KEYS, params, context)
        self.use_bearing = context.bearing_source == "true"
        self.state = ARMED

    def reset(self) -> None:
        """The guard starts armed."""
        self.state = ARMED

    def __call__(self, m: Measurement) -> LawResult:
        if self.use_bearing:
            out = robust_true_bearing_scalar(m.range_m, m.bearing_rad, m.t_s, self.state,
                                             self.params)
        else:
            out = robust_range_only_scalar(m.range_m, m.range_rate_mps, m.t_s, self.state,
                                           self.params)
        self.state = out.state
        diagnostics = {"guard": 1.0 if out.guard else 0.0, "chord_lo_m": out.chord_lo_m}
        return _new(LawResult, (out.turn_rate_radps, diagnostics, out.eta, out.inside_aux,
                                out.barrier_breach))


def _extended_params(kind: type, keys: tuple[str, ...], params: Mapping[str, Any],
                     context: LawContext) -> Any:
    """``kind(BLFParams(...), **the keys of params among keys)``: the paper's parameters and an
    extension's own; a ``ParameterError`` as the ``ValueError`` naming the key (the twin reports
    a law constructor's ValueError by its text)."""
    blf = BLFParams(context.circles, context.speed_mps, params["delta"], params["kappa"],
                    context.direction, params.get("barrier_floor", DEFAULT_BARRIER_FLOOR))
    try:
        return kind(blf, **{key: params[key] for key in keys if key in params})
    except ParameterError as error:
        raise ValueError(f"{error.key} = {error.value!r} {error.rule}") from None


SPACED_PARAM_KEYS = ("near_m", "lane_m", "hold_s")
"""The optional ``[controller.params]`` of ``"blf_spaced"`` (defaults in ``control.spacing``)."""


class SpacedBLFLaw:
    """The BLF law with the priority lane rule of ``control.spacing`` (docs/fleet-finding.md);
    params: delta [-], kappa [rad/s] (``controller.delta``, ``controller.kappa``) and the
    optional ``SPACED_PARAM_KEYS`` of ``[controller.params]``. Reads ``m.neighbours`` (empty
    unless ``[fleet] neighbour_ranges = true``; with none it is the paper's law). Diagnostics:
    ``lane`` (1 on the outer lane, else 0) and ``nearest_m`` (the nearest neighbour's centre
    distance [m], NaN without one)."""

    diagnostics = ("lane", "nearest_m")

    def __init__(self, params: Mapping[str, Any], context: LawContext) -> None:
        self.params = _extended_params(SpacingParams, SPACED_PARAM_KEYS, params, context)
        self.use_bearing = context.bearing_source == "true"
        self.state = IN_LANE

    def reset(self) -> None:
        """Back on C_d."""
        self.state = IN_LANE

    def __call__(self, m: Measurement) -> LawResult:
        readings = [NeighbourReading(n.distance_m, n.range_m) for n in m.neighbours]
        self.state = step_lane(self.state, m.t_s, m.range_m, readings, self.params)
        blf = lane_params(self.state, self.params)
        if self.use_bearing:
            out = blf_turn_rate(m.range_m, m.bearing_rad, blf)
            omega, eta = float(out.turn_rate_radps), float(out.eta)
            inside, breach = bool(out.inside_aux), bool(out.barrier_breach)
        else:
            omega, eta, inside, breach = blf_range_only_scalar(m.range_m, m.range_rate_mps, blf)
        diagnostics = {"lane": 1.0 if self.state.out else 0.0, "nearest_m": nearest(readings)}
        return _new(LawResult, (omega, diagnostics, eta, inside, breach))


BUILTIN_LAWS = {"blf": BLFLaw, "cao": CaoLaw, "blf_robust": RobustBLFLaw,
                "blf_spaced": SpacedBLFLaw}
