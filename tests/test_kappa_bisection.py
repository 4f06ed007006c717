"""The tight Theorem 6 constant: bisection over kappa on the ideal reference model."""

from __future__ import annotations

import math

import pytest

from twin.control import (
    EntryCount,
    ParameterError,
    certify,
    count_entries,
    eta,
    least_single_entry_kappa,
    scan_entries,
    single_entry_is_upward_closed,
    theta_grid,
)

from .test_laws import PAPER, R0, THETA0, V

DELTA = 0.5


def test_counterexample_start_needs_more_than_the_papers_threshold():
    """certificate.py's counterexample: kappa* lies above k V delta^2 e^(-2 W0) (Theorem 6 as
    printed fails there) and below k V delta^2 (the proven constant); the bracket's two ends
    give two entries and one."""
    b = least_single_entry_kappa(PAPER, V, DELTA, 1.6, 2.3, rel_tol=1e-2)
    assert b.status == "bracketed"
    assert b.kappa_high / b.kappa_low - 1.0 <= 1e-2
    assert b.kappa_threshold * 1.001 < b.kappa_low < b.kappa_high < b.kappa_proof
    low = count_entries(PAPER, V, DELTA, b.kappa_low, 1.6, 2.3, dt_s=2e-3)
    high = count_entries(PAPER, V, DELTA, b.kappa_high, 1.6, 2.3, dt_s=2e-3)
    assert low.final and low.entries >= 2
    assert high.final and high.entries <= 1
    assert b.evaluations[0].kappa == pytest.approx(b.kappa_proof)


def test_papers_start_is_single_below_its_threshold():
    """The paper's Sec. VI start: its figures' kappa = 0.05 gives one entry and 0.015 more than
    one, and the least kappa for one entry lies between them, below the threshold 0.0433."""
    b = least_single_entry_kappa(PAPER, V, DELTA, R0, THETA0, rel_tol=1e-2)
    assert b.kappa_threshold == pytest.approx(0.0433, abs=1e-4)
    assert b.status == "bracketed"
    assert 0.015 < b.kappa_low < b.kappa_high < b.kappa_threshold
    assert count_entries(PAPER, V, DELTA, 0.05, R0, THETA0).entries == 1
    assert count_entries(PAPER, V, DELTA, 0.015, R0, THETA0).entries >= 2


def test_a_start_near_the_equilibrium_never_enters_twice():
    """From (r_d, pi/2 + small) eta0 < phi(r_a): no entry for any kappa, so kappa* <= kappa_min."""
    b = least_single_entry_kappa(PAPER, V, DELTA, 1.0, math.pi / 2 + 0.05, rel_tol=1e-2)
    assert b.status == "below_min" and b.kappa_high == 1e-3 and math.isnan(b.kappa_low)
    assert all(e.entries == 0 and e.final for e in b.evaluations)


def test_a_count_is_final_only_when_it_cannot_change():
    """Too short a run: a single entry so far is not final unless eta < phi(r_a)."""
    short = count_entries(PAPER, V, DELTA, 0.05, R0, THETA0, duration_s=2.0, max_duration_s=2.0)
    assert not short.final
    full = count_entries(PAPER, V, DELTA, 0.05, R0, THETA0, duration_s=2.0)
    assert full.final and full.duration_s > 2.0 and full.entries == 1


def test_monotonicity_check_sees_a_switch_back():
    def c(kappa, n):
        return EntryCount(kappa, n, True, 20.0, 0.5, ())

    assert single_entry_is_upward_closed([c(0.01, 3), c(0.02, 2), c(0.03, 1), c(0.04, 0)])
    assert not single_entry_is_upward_closed([c(0.01, 3), c(0.02, 1), c(0.03, 2), c(0.04, 1)])
    assert single_entry_is_upward_closed([c(0.02, 1), EntryCount(0.03, 2, False, 1, 1, ())])


def test_scan_at_the_counterexample_is_upward_closed():
    kappas = [0.005, 0.01, 0.015, 0.018, 0.0195, 0.021, 0.03, 0.06, 0.12, 0.21]
    counts = scan_entries(PAPER, V, DELTA, 1.6, 2.3, kappas)
    assert all(c.final for c in counts)
    assert [c.entries <= 1 for c in counts] == [False] * 4 + [True] * 6
    assert single_entry_is_upward_closed(counts)


def test_theta_grid_lies_in_theta_and_reaches_its_edges():
    starts = theta_grid(PAPER, DELTA, 0.1, math.radians(10))
    assert len(starts) > 50
    assert all(r >= PAPER.auxiliary_m and 0 < t < math.pi and eta(r, t, PAPER) < DELTA
               for r, t in starts)
    radii = {round(r, 9) for r, _ in starts}
    assert min(radii) == pytest.approx(PAPER.auxiliary_m)
    # the last radius with phi(r) < delta is 1.9 m (phi(2.0) = 0.52 > 0.5)
    assert max(radii) == pytest.approx(1.9)
    assert all(certify(PAPER, V, DELTA, 0.05, r, t).in_theta for r, t in starts)


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"rel_tol": 0.0}, "rel_tol"),
    ({"kappa_min": -1.0}, "kappa_min"),
    ({"kappa_min": 0.5}, "kappa_min"),
])
def test_bad_search_settings_are_refused(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        least_single_entry_kappa(PAPER, V, DELTA, 1.6, 2.3, **kwargs)


def test_a_start_outside_theta_is_refused():
    with pytest.raises(ParameterError, match="Theta"):
        least_single_entry_kappa(PAPER, V, DELTA, 1.6, 0.2)  # eta0 > delta
