"""The batched many-worlds path for sweeps: many runs stepped together, same results as one by one.

``run_batch(scenarios)`` returns, for every scenario, the ``RunResult`` that
``loop.run_scenario(scenario)`` returns: every trace column, every event and every summary value
equal (``summary["timing"]`` aside, which here also carries ``batch_size``). How:

- worlds are grouped by physics time step (one MuJoCo model per group) and cut into chunks of
  at most ``max_worlds``; a chunk runs as a lane per thread (``_run_lanes``: one-thread
  ``mujoco.batch.Batch`` objects, each driven by its own Python thread, so one lane's law and
  traces run while the others step), or as one batch on ``nthread`` threads when it is small;
- the controller schedule of every world is precomputed (``batch_plan``); the worlds step in
  common blocks up to the next command that needs a frame not yet captured (``batch_schedule``);
- the law runs vectorised across the worlds' ticks of each block (``batch_law``); the trace and
  summary are filled per world at the end (``batch_trace``).

A world MuJoCo warns about leaves its batch and is run again by ``run_scenario``, which gives
exactly the one-at-a-time result (``status: "error"`` and its message); the other worlds go on.
So does a world the plan cannot reproduce (``UnbatchableError``). No recording sinks here: a
sweep runs with recording off.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

from khepera_twin.batch_plan import WorldPlan, plan_world
from khepera_twin.batch_run import BatchRun
from khepera_twin.batch_trace import fill_trace, world_result
from khepera_twin.exceptions import TwinError
from khepera_twin.loop import RunResult, run_scenario
from khepera_twin.physics import KheperaPhysics
from khepera_twin.scenario import Scenario
from khepera_twin.sweep.execute import available_cores

MAX_WORLDS = 128
"""Worlds per ``mujoco.batch.Batch``: bounds memory (about 5 MB per world of 150 s, with its
trace: 1,000 runs of a sweep peak at 0.7 GB in chunks of this many)."""
MIN_BATCH = 2
"""Fewer worlds of one time step than this gain nothing from a batch."""
MIN_LANE_WORLDS = 8
"""Worlds per lane at least (``_run_lanes``); fewer go in one batch on all threads."""


def group_by_timestep(scenarios: Sequence[Scenario]) -> dict[int, list[int]]:
    """Indices of ``scenarios`` by physics time step [ns], in order of first appearance."""
    groups: dict[int, list[int]] = {}
    for i, scenario in enumerate(scenarios):
        groups.setdefault(scenario.physics.timestep_ns, []).append(i)
    return groups


def batchable(scenarios: Sequence[Scenario]) -> bool:
    """Whether ``run_batch`` would step at least ``MIN_BATCH`` of these worlds together."""
    return any(len(ix) >= MIN_BATCH for ix in group_by_timestep(scenarios).values())


def run_batch(
    scenarios: Sequence[Scenario], *, nthread: int = 0, max_worlds: int = MAX_WORLDS
) -> list[RunResult]:
    """Run every scenario headless, many worlds at once; results in the order given.

    Args:
        scenarios: validated scenarios (any mix of time steps, rates, laws, durations).
        nthread: lanes, each a one-thread ``mujoco.batch.Batch`` on its own Python thread
            (0: all CPUs); a chunk too small for two lanes is one batch on ``nthread`` threads.
        max_worlds: worlds per batch, >= 1.
    """
    if max_worlds < 1:
        raise ValueError(f"max_worlds = {max_worlds!r}: must be >= 1")
    results: list[RunResult | None] = [None] * len(scenarios)
    for indices in group_by_timestep(scenarios).values():
        for first in range(0, len(indices), max_worlds):
            chunk = indices[first : first + max_worlds]
            for i, result in _run_chunk([scenarios[i] for i in chunk], nthread).items():
                results[chunk[i]] = result
    return results  # type: ignore[return-value]


def _run_chunk(scenarios: list[Scenario], nthread: int) -> dict[int, RunResult]:
    """Results of worlds of one time step by index into ``scenarios``."""
    plans: dict[int, WorldPlan] = {}
    for i, scenario in enumerate(scenarios):
        # UnbatchableError, or whatever the one-at-a-time loop reports its own way: below
        with contextlib.suppress(Exception):
            plans[i] = plan_world(scenario)
    results: dict[int, RunResult] = {}
    if len(plans) >= MIN_BATCH:
        results = _run_lanes(list(plans.items()), nthread)
    for i, scenario in enumerate(scenarios):
        if i not in results:
            results[i] = run_scenario(scenario)
    return results


def _run_lanes(items: list[tuple[int, WorldPlan]], nthread: int) -> dict[int, RunResult]:
    """The worlds in one lane per core, each a one-thread batch driven by its own thread.

    A batch's Python part (law, reading, traces) holds the GIL while its MuJoCo threads wait;
    with a lane per core, one lane's Python runs while the other lanes step (``Batch.rollout``
    releases the GIL). Each world's numbers do not depend on its batch."""
    lanes = min(nthread or available_cores(), len(items) // MIN_LANE_WORLDS)
    if lanes < 2:
        return _run_plans(items, nthread)
    groups = [items[lane::lanes] for lane in range(lanes)]
    with ThreadPoolExecutor(lanes) as pool:
        done = list(pool.map(lambda group: _run_plans(group, 1), groups))
    return {i: result for results in done for i, result in results.items()}


def _run_plans(items: list[tuple[int, WorldPlan]], nthread: int) -> dict[int, RunResult]:
    """Step the planned worlds in one batch; worlds that failed are left out of the result."""
    start = time.perf_counter()
    plans = [plan for _, plan in items]
    try:
        physics = KheperaPhysics(plans[0].scenario.physics.timestep_s)
    except TwinError:  # the one-at-a-time loop reports it per run
        return {}
    run = BatchRun(plans, physics, nthread)
    run.run()
    wall_s = (time.perf_counter() - start) / len(plans)
    results = {}
    for w, (i, plan) in enumerate(items):
        if w not in run.failed:
            trace = fill_trace(plan, *run.world_rows(w), run.layout.wheel_radius_m)
            results[i] = world_result(plan, trace, wall_s, len(plans))
    return results
