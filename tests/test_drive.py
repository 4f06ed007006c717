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
