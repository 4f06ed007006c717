"""The built-in laws through the law interface give the paper functions' floats exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.control.blf import BLFParams, blf_range_only_scalar, blf_turn_rate
from twin.control.cao import cao_turn_rate, cao_turn_rate_from_bearing
from twin.control.circles import Circles
from twin.law.builtin import BLFLaw, CaoLaw
from twin.law.record import LawContext, Measurement
from twin.law.reference import resolve_law
from twin.trace.columns import COLUMNS, Trace, law_column, trace_columns

CIRCLES = Circles(1.0, 0.7, 0.4)
V = 0.6


def _context(direction: str, bearing_source: str) -> LawContext:
    return LawContext(CIRCLES, V, direction, 50.0, bearing_source, 1)


def _measurements(n: int = 400):
    rng = np.random.default_rng(5)
    for r, rdot, theta in zip(rng.uniform(0.5, 2.0, n), rng.uniform(-0.7, 0.7, n),
                              rng.uniform(0, 2 * math.pi, n), strict=True):
        yield Measurement(1.0, 0.02, float(r), float(rdot), float(theta), V, CIRCLES, "cw", {})


@pytest.mark.parametrize("direction", ["cw", "ccw"])
def test_blf_law_equals_the_paper_functions(direction):
    params = BLFParams(CIRCLES, V, 0.5, 0.015, direction)
    only = BLFLaw({"delta": 0.5, "kappa": 0.015}, _context(direction, "range_only"))
    true = BLFLaw({"delta": 0.5, "kappa": 0.015}, _context(direction, "true"))
    for m in _measurements():
        got = only(m)
        omega, eta, inside, breach = blf_range_only_scalar(m.range_m, m.range_rate_mps, params)
        assert (got.turn_rate_radps, got.inside_aux, got.barrier_breach) == (omega, inside,
                                                                             breach)
        assert got.eta == eta or (math.isnan(got.eta) and math.isnan(eta))
        ref = blf_turn_rate(m.range_m, m.bearing_rad, params)
        got = true(m)
        assert got.turn_rate_radps == float(ref.turn_rate_radps)
        assert got.inside_aux == bool(ref.inside_aux)


@pytest.mark.parametrize("direction", ["cw", "ccw"])
def test_cao_law_equals_the_paper_functions(direction):
    only, true = CaoLaw({}, _context(direction, "range_only")), CaoLaw({}, _context(direction,
                                                                                "true"))
    for m in _measurements():
        ref = cao_turn_rate(m.range_m, m.range_rate_mps, CIRCLES, V, direction)
        assert only(m).turn_rate_radps == float(ref.turn_rate_radps)
        ref = cao_turn_rate_from_bearing(m.range_m, m.bearing_rad, CIRCLES, V, direction)
        assert true(m).turn_rate_radps == float(ref.turn_rate_radps)
        assert math.isnan(true(m).eta)


def test_builtin_references_resolve_to_the_builtin_classes():
    assert resolve_law("blf").target is BLFLaw and resolve_law("blf").builtin
    assert resolve_law("cao").target is CaoLaw and resolve_law("cao").diagnostics == ()


def test_law_columns_follow_the_trace_columns_as_float64():
    columns = trace_columns(("h", "nominal"))
    assert columns[: len(COLUMNS)] == COLUMNS
    assert [c.name for c in columns[len(COLUMNS):]] == ["law_h", "law_nominal"]
    assert law_column("h") == "law_h"
    trace = Trace(4, ("h",))
    assert trace.columns["law_h"].dtype == np.float64
    assert list(trace.view())[-1] == "law_h"
