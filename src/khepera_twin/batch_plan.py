"""Everything about one world of a batch that is known before its physics runs.

The one-at-a-time loop (``loop.run_scenario``) knows every event instant up front; so does this
module, and more: apart from the MoCap positions, the whole controller schedule is a function of
the seed. For each controller tick k (time t_k [ns]):

- frame f_k = floor((t_k - latency) / period) (-1 before the first arrival); it is *new* when
  f_k != f_(k-1), *lost* when the MoCap occluded it, *valid* when new and not lost;
- h_k, the last valid tick <= k: the tick whose law output, estimate and wheel command hold at k;
- watchdog_k = t_k - arrival(f_(h_k)) > stale_after (arrival 0 when h_k = -1). The controller's
  sticky flag equals this: while no valid frame arrives the left side only grows;
- the estimator differences a valid tick against the previous valid tick p_k, over
  T_k = stamp_k - stamp_(p_k) [s], unless the watchdog was on before k (then it restarts: rdot = 0);
- the command of tick k takes effect at step ceil((t_k + link latency) / dt) (kept monotone).

A tick's command is computable once the frame of h_k is captured: its *ready step*. Only the law
(r, rdot -> Omega) needs the physics, so the batch can step every world up to the first command
that is not yet computable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from khepera_twin.drive import WheelCommand, unicycle_to_wheels
from khepera_twin.exceptions import TwinError
from khepera_twin.loop import RunGenerators, tick_times_ns
from khepera_twin.mocap import MocapSensor
from khepera_twin.scenario import NS_PER_S, Scenario


class UnbatchableError(TwinError):
    """A scenario the batched path cannot reproduce exactly; it runs one at a time instead."""


@dataclass(frozen=True)
class WorldPlan:
    """The precomputed schedule of one world; arrays have one entry per controller tick.

    Entries marked "valid ticks only" are meaningful where ``valid`` is True.

    Attributes:
        scenario: the validated scenario.
        ticks_ns: tick times t_k [ns].
        tick_step: physics steps done when tick k reads the true pose: floor(t_k / dt) [-].
        due_step: step at which tick k's command takes effect [-].
        last_at_due: tick k's command is the last one taking effect at its due step.
        valid: a new, unoccluded frame arrives at tick k (the law runs).
        lost: a new, occluded frame arrives at tick k (``frame_lost``).
        watchdog: the watchdog is on at tick k (wheels commanded to zero).
        held: index of the last valid tick <= k, -1 before the first.
        previous: valid ticks only: the valid tick the estimator differences against, or -1.
        period_s: valid ticks only: estimator period T [s] (NaN when ``previous`` is -1).
        capture_step: valid ticks only: step at which the tick's frame is captured [-].
        ready_step: capture step of ``held`` (-1 when none): tick k's command is known then.
        noise: valid ticks only: the frame's (dx [m], dy [m], dyaw [rad]) noise, (K, 3).
        final_step: steps the one-at-a-time loop runs (to the last command's due step).
        mocap_lost: occluded frames over the run (``summary["mocap_frames_lost"]``).
        initial_command: wheel command before the first valid frame (Omega = 0).
    """

    scenario: Scenario
    ticks_ns: np.ndarray
    tick_step: np.ndarray
    due_step: np.ndarray
    last_at_due: np.ndarray
    valid: np.ndarray
    lost: np.ndarray
    watchdog: np.ndarray
    held: np.ndarray
    previous: np.ndarray
    period_s: np.ndarray
    capture_step: np.ndarray
    ready_step: np.ndarray
    noise: np.ndarray
    final_step: int
    mocap_lost: int
    initial_command: WheelCommand

    @property
    def ticks(self) -> int:
        return int(self.ticks_ns.size)


def shifted(values: np.ndarray, fill: float | bool) -> np.ndarray:
    """values one tick later along axis 0: out[k] = values[k - 1], out[0] = fill."""
    out = np.empty_like(values)
    out[:1] = fill
    out[1:] = values[:-1]
    return out


def plan_world(scenario: Scenario) -> WorldPlan:
    """The schedule of ``scenario`` with the random streams ``run_scenario`` draws (same order).

    Raises ``UnbatchableError`` when the estimator would see a non-positive period (then the
    one-at-a-time loop repeats the previous rdot, a sequential rule this plan does not model).
    """
    generators = RunGenerators.from_seed(scenario.seed)
    c, m = scenario.controller, scenario.mocap
    ticks = tick_times_ns(
        scenario.duration_ns, c.period_ns, round(c.jitter_s * NS_PER_S), generators.loop_jitter
    )
    sensor = MocapSensor(m, scenario.duration_ns, generators.mocap_noise, generators.mocap_dropout)
    step, per, lat = scenario.physics.timestep_ns, sensor.period_ns, sensor.latency_ns
    k = np.arange(ticks.size, dtype=np.int64)

    frame = np.where(ticks >= lat, (ticks - lat) // per, -1)
    new = (frame >= 0) & (frame != shifted(frame, -1))
    occluded = sensor.lost_mask[np.maximum(frame, 0)]
    valid, lost = new & ~occluded, new & occluded
    held = np.maximum.accumulate(np.where(valid, k, -1))
    arrival = frame * per + lat
    last_valid_ns = np.where(held >= 0, arrival[np.maximum(held, 0)], 0)
    watchdog = ticks - last_valid_ns > round(c.stale_after_s * NS_PER_S)

    restart = valid & shifted(watchdog, False)
    previous = np.where(valid & ~restart, shifted(held, -1), -1)
    stamp_s = (frame * per if c.range_rate_clock == "frame" else ticks) / NS_PER_S
    period = np.where(previous >= 0, stamp_s - stamp_s[np.maximum(previous, 0)], math.nan)
    if np.any(period[previous >= 0] <= 0.0):
        raise UnbatchableError(f"{scenario.name}: estimator period <= 0 at some tick")

    capture_step = np.where(valid, frame * per // step, -1)
    due = -(-(ticks + round(scenario.link.latency_s * NS_PER_S)) // step)
    due = np.maximum.accumulate(due)
    noise = np.zeros((ticks.size, 3))
    noise[valid] = _frame_noise(sensor)[frame[valid]]
    return WorldPlan(
        scenario=scenario,
        ticks_ns=ticks,
        tick_step=ticks // step,
        due_step=due,
        last_at_due=np.append(due[1:] != due[:-1], True),
        valid=valid,
        lost=lost,
        watchdog=watchdog,
        held=held,
        previous=previous,
        period_s=period,
        capture_step=capture_step,
        ready_step=np.where(held >= 0, capture_step[np.maximum(held, 0)], -1),
        noise=noise,
        final_step=int(due[-1]),
        mocap_lost=int(sensor.lost_mask[: scenario.duration_ns // per + 1].sum()),
        initial_command=unicycle_to_wheels(scenario.robot.speed_mps, 0.0),
    )


def _frame_noise(sensor: MocapSensor) -> np.ndarray:
    """The (frame_count, 3) noise ``MocapSensor.measure`` adds (frame n gets row n), read-only."""
    noise = sensor.noise_table
    if noise.shape != (sensor.frame_count, 3):
        raise UnbatchableError(f"unexpected MoCap noise layout {noise.shape}")
    return noise
