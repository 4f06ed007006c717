"""The controller's law step for many worlds at once: frames -> r, rdot -> Omega -> wheel units.

Per valid tick (what ``controller.CircumnavigationController.tick`` does for a new, valid frame):

    frame   = true pose at capture + noise; yaw wrapped by math.remainder(., 2 pi)
    r       = |p - H| (math.hypot)
    rdot    = (r - r_prev) / T, or 0 after a (re)start
    Omega   = the scenario's law (BLF range-only or true-bearing, or Cao), 0 inside C_a
    units   = round((V -+ Omega d_w / 2) / unit), clamped to +-1200 (drive.unicycle_to_wheels)

``control.laws`` is evaluated on arrays: the BLF law with per-tick parameter arrays (the
functions read the parameters arithmetically, so arrays broadcast), the Cao law per group of equal
circles and speed. Its array path gives the same floats as its scalar path. ``math.hypot``,
``math.atan2`` and ``math.remainder`` are applied element by element: numpy's ``hypot`` and
``arctan2`` differ from them in the last bit for some inputs; ``np.rint`` equals Python's
``round`` (both round half to even).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from khepera_twin.control.laws import (
    BLFParams,
    blf_turn_rate,
    blf_turn_rate_range_only,
    cao_turn_rate,
    cao_turn_rate_from_bearing,
)
from khepera_twin.hardware import MAX_SPEED_UNITS, SPEED_UNIT_MPS, WHEEL_BASE_M
from khepera_twin.scenario import Scenario

TWO_PI = 2 * math.pi


class LawKey(NamedTuple):
    """Worlds whose laws can be evaluated in one call (Cao: equal circles and speed too)."""

    law: str
    bearing: bool
    direction: str
    cao_setting: tuple[Any, ...] = ()


def law_key(scenario: Scenario) -> LawKey:
    c = scenario.controller
    setting = () if c.law == "blf" else (scenario.circles, scenario.robot.speed_mps)
    return LawKey(c.law, c.bearing_source == "true", c.direction, setting)


class _Geometry(NamedTuple):
    """``control.laws``' circle constants, one entry per tick: k, r_d, r_a, q(r_d), atan(beta)."""

    k: np.ndarray
    r_d: np.ndarray
    r_a: np.ndarray
    q_d: np.ndarray
    atan_beta: np.ndarray


@dataclass(frozen=True)
class ArrayBLFParams:
    """``BLFParams`` with one value per tick (a slice of ``LawTable``), for the array path."""

    speed_mps: np.ndarray
    delta: np.ndarray
    kappa: np.ndarray
    direction: str
    barrier_floor: np.ndarray
    _geometry: _Geometry


class LawTable:
    """Per-world law parameters spread over the capture items (each item's world's values)."""

    FIELDS = ("speed_mps", "delta", "kappa", "barrier_floor", "tx", "ty", *_Geometry._fields)

    def __init__(self, scenarios: list[Scenario], item_world: np.ndarray) -> None:
        rows = [self._world_row(s) for s in scenarios]
        table = np.array(rows, dtype=float).reshape(len(scenarios), len(self.FIELDS))
        self.columns = {name: table[item_world, i] for i, name in enumerate(self.FIELDS)}

    @staticmethod
    def _world_row(s: Scenario) -> list[float]:
        c = s.controller
        geometry: list[float] = [math.nan] * len(_Geometry._fields)
        delta = kappa = floor = math.nan
        if c.law == "blf":
            p = BLFParams(s.circles, s.robot.speed_mps, c.delta, c.kappa, c.direction)
            geometry = list(p.geometry)  # the laws' own circle constants
            delta, kappa, floor = p.delta, p.kappa, p.barrier_floor
        return [s.robot.speed_mps, delta, kappa, floor, s.target.x_m, s.target.y_m, *geometry]

    def blf_params(self, items: slice | np.ndarray, direction: str) -> ArrayBLFParams:
        """The BLF parameters of capture ``items`` (a slice or indices into the item list)."""
        col = self.columns
        geometry = _Geometry(*(col[name][items] for name in _Geometry._fields))
        return ArrayBLFParams(
            col["speed_mps"][items],
            col["delta"][items],
            col["kappa"][items],
            direction,
            col["barrier_floor"][items],
            geometry,
        )


def hypot(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Element-wise ``math.hypot`` (what ``estimator`` and ``loop`` use) [m]."""
    return np.array(list(map(math.hypot, dx.tolist(), dy.tolist())), dtype=float)


def atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Element-wise ``math.atan2`` [rad]."""
    return np.array(list(map(math.atan2, y.tolist(), x.tolist())), dtype=float)


def yaw_of(qpos: np.ndarray) -> np.ndarray:
    """Yaw of free-joint quaternions (..., 7) as ``KheperaPhysics.pose`` computes it [rad]."""
    qw, qx, qy, qz = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
    return atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def frame_bearing(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, tx, ty) -> np.ndarray:
    """theta = (psi - atan2(H_y - y, H_x - x)) mod 2 pi [rad], as ``TurnRateLaw.bearing``."""
    return (yaw - atan2(ty - y, tx - x)) % TWO_PI


def evaluate_law(
    key: LawKey,
    table: LawTable,
    items: slice | np.ndarray,
    r: np.ndarray,
    rdot: np.ndarray,
    theta: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Omega [rad/s], eta, inside_aux, barrier_breach) of capture ``items`` of one law group."""
    if key.law == "blf":
        params = table.blf_params(items, key.direction)
        out = (
            blf_turn_rate(r, theta, params)
            if key.bearing
            else blf_turn_rate_range_only(r, rdot, params)
        )
    else:
        circles, speed = key.cao_setting
        if key.bearing:
            out = cao_turn_rate_from_bearing(r, theta, circles, speed, key.direction)
        else:
            out = cao_turn_rate(r, rdot, circles, speed, key.direction)
    return (
        np.asarray(out.turn_rate_radps, dtype=float),
        np.asarray(out.eta, dtype=float),
        np.asarray(out.inside_aux, dtype=bool),
        np.asarray(out.barrier_breach, dtype=bool),
    )


_SIDES = np.array([-1.0, 1.0])
"""V + side * (Omega d_w / 2) for the (left, right) wheels; -1 * x is exact, so this is V - x."""


def wheel_units(speed_mps: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((left, right) units (m, 2), saturated (m,)) of V -+ Omega d_w / 2, as
    ``drive.unicycle_to_wheels``: round half to even, clamp to +-1200 units."""
    half = 0.5 * omega * WHEEL_BASE_M
    units = np.rint((speed_mps[:, None] + half[:, None] * _SIDES) / SPEED_UNIT_MPS)
    saturated = np.abs(units).max(axis=1) > MAX_SPEED_UNITS
    if saturated.any():
        np.clip(units, -MAX_SPEED_UNITS, MAX_SPEED_UNITS, out=units)
    return units, saturated
