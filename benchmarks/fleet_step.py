"""Cost of one physics step of a fleet: ``FleetPhysics.step`` for N robots in one MuJoCo scene.

Usage: ``.venv/bin/python benchmarks/fleet_step.py [--steps 2000] [--repeats 5]
[--timestep 0.002]``.

Every robot drives its own circle (0.2 m/s, turn rate 0.5 rad/s), the robots 1 m apart so no two
touch: the figure is the cost of N robots on the floor, without robot-robot contacts (the last
row, "N=2 pressing", is two robots pushing shell against shell). N = 1 is
measured both as ``KheperaPhysics`` (the single-robot accessor) and as a fleet of one. Printed:
the median over ``--repeats`` interleaved runs of the wall time per physics step [us], its min
and max, and the median per robot. Wall time on a shared machine: compare the rows of one run.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

from twin.robot.physics import FleetPhysics, KheperaPhysics

BLOCK = 10
SPEED_MPS, TURN_RADPS = 0.2, 0.5


def _lone(timestep_s: float) -> Callable[[int], None]:
    physics = KheperaPhysics(timestep_s)
    half = 0.5 * TURN_RADPS * physics.wheel_base_m
    physics.reset(0.0, 0.0, 0.0, SPEED_MPS)
    physics.set_wheel_speeds(SPEED_MPS - half, SPEED_MPS + half)
    return physics.step


def _fleet(timestep_s: float, count: int) -> Callable[[int], None]:
    fleet = FleetPhysics(timestep_s, [f"khepera{i + 1}" for i in range(count)])
    fleet.reset([(float(i), 0.0, 0.0, SPEED_MPS) for i in range(count)])
    for i in range(count):
        robot = fleet.robot(i)
        half = 0.5 * TURN_RADPS * robot.wheel_base_m
        robot.set_wheel_speeds(SPEED_MPS - half, SPEED_MPS + half)
    return fleet.step


def _pressing(timestep_s: float) -> Callable[[int], None]:
    """Two robots face to face, shells touching, both driving into the other (0.2 m/s)."""
    fleet = FleetPhysics(timestep_s, ["khepera1", "khepera2"])
    fleet.reset([(-0.07, 0.0, 0.0, 0.0), (0.07, 0.0, math.pi, 0.0)])
    for i in range(2):
        fleet.robot(i).set_wheel_speeds(SPEED_MPS, SPEED_MPS)
    fleet.step(500)  # into steady pressing
    if not fleet.robot_contacts():
        raise RuntimeError("the pressing robots are not in contact")
    return fleet.step


def per_step_us(steppers: list[Callable[[int], None]], steps: int,
                repeats: int) -> list[list[float]]:
    """Wall time per physics step [us] of each stepper, ``repeats`` runs of ``steps`` steps
    (blocks of 10). The runs are interleaved (every stepper once per repeat), so a burst of
    load from the machine's other users falls on all rows alike."""
    blocks = steps // BLOCK
    times: list[list[float]] = [[] for _ in steppers]
    for step in steppers:
        step(BLOCK)  # warm the caches
    for _ in range(repeats):
        for row, step in zip(times, steppers, strict=True):
            start = time.perf_counter()
            for _ in range(blocks):
                step(BLOCK)
            row.append((time.perf_counter() - start) / (blocks * BLOCK) * 1e6)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--timestep", type=float, default=0.002)
    args = parser.parse_args()
    rows = [("KheperaPhysics", 1, _lone(args.timestep))]
    rows += [(f"FleetPhysics N={n}", n, _fleet(args.timestep, n)) for n in (1, 2, 3, 5)]
    rows.append(("N=2 pressing", 2, _pressing(args.timestep)))
    print(f"{args.steps} steps x {args.repeats} repeats, timestep {args.timestep} s, "
          f"blocks of {BLOCK}")
    print(f"{'accessor':<20} {'us/step median':>14} {'min':>8} {'max':>8} {'us/robot':>9}")
    measured = per_step_us([step for _, _, step in rows], args.steps, args.repeats)
    for (label, count, _), times in zip(rows, measured, strict=True):
        median = statistics.median(times)
        print(f"{label:<20} {median:>14.1f} {min(times):>8.1f} {max(times):>8.1f} "
              f"{median / count:>9.1f}")


if __name__ == "__main__":
    main()
