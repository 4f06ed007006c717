"""Wheel conversion, Khepera speed units, clamp and the command link."""

from __future__ import annotations

import pytest

from twin.robot.drive import CommandLink, to_speed_units, unicycle_to_wheels, wheel_command
from twin.robot.hardware import MAX_WHEEL_SPEED_MPS, SPEED_UNIT_MPS, WHEEL_BASE_M


def test_paper_wheel_split_in_units():
    cmd = unicycle_to_wheels(0.6, -0.6)
    assert cmd.left_units == round((0.6 + 0.3 * WHEEL_BASE_M) / SPEED_UNIT_MPS)
    assert cmd.right_units == round((0.6 - 0.3 * WHEEL_BASE_M) / SPEED_UNIT_MPS)
    assert cmd.left_mps == pytest.approx(0.6 + 0.3 * WHEEL_BASE_M, abs=SPEED_UNIT_MPS / 2)
    assert not cmd.saturated


def test_clamp_at_1200_units():
    assert to_speed_units(1.0) == (1200, True)
    assert to_speed_units(-1.0) == (-1200, True)
    cmd = unicycle_to_wheels(0.6, 10.0)
    assert cmd.right_units == 1200 and cmd.saturated
    assert cmd.right_mps == pytest.approx(MAX_WHEEL_SPEED_MPS)
    assert wheel_command(5000, -5000).left_units == 1200


def test_link_delays_to_the_next_step_boundary_in_order():
    link = CommandLink(latency_ns=10_000_000, grid_ns=2_000_000)
    assert link.send(1_000_000, 0.1, 0.1) == 12_000_000
    assert link.send(2_000_000, 0.2, 0.2) == 12_000_000
    assert link.pop() == (12_000_000, 0.1, 0.1)
    assert link.next_due_ns() == 12_000_000


def test_each_wheel_is_to_speed_units_of_its_rim_speed():
    for v in (0.0, 0.3, 0.6, 0.8, -0.4):
        for omega in (-30.0, -2.0, -0.6, 0.0, 0.001, 0.6, 2.0, 30.0):
            half = 0.5 * omega * WHEEL_BASE_M
            (left, sat_l), (right, sat_r) = to_speed_units(v - half), to_speed_units(v + half)
            cmd = unicycle_to_wheels(v, omega)
            assert cmd == (left, right, left * SPEED_UNIT_MPS, right * SPEED_UNIT_MPS,
                           sat_l or sat_r)
            assert type(cmd.saturated) is bool and type(cmd.left_units) is int
