"""Every event of an offline run, known before it starts, in processing order."""

from __future__ import annotations

import numpy as np

from twin.robot.drive import due_ns
from twin.sim.plant import Plant

CAPTURE, COMMAND, TICK = 0, 1, 2


def loop_schedule(
    ticks: np.ndarray, frame_for_tick: np.ndarray, plant: Plant
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every event of the run in processing order: int64 arrays of times [ns], kinds, indices
    and the physics steps to take before each.

    All instants are known before the run starts: captures of the frames the ticks will read,
    each tick, and each tick's command taking effect ``link.latency_s`` later on the step grid.
    At one instant: captures first, then commands of earlier ticks, then the tick, then a command
    the tick itself sends with zero delay (the order ``Plant.advance_to`` would follow).
    """
    step, latency = plant.step_ns, plant.link.latency_ns
    frames = np.asarray(plant.capture_frames, dtype=np.int64)
    due = due_ns(ticks, latency, step)
    due = np.maximum.accumulate(due) if due.size else due  # FIFO, as CommandLink.send keeps it
    k = np.arange(ticks.size, dtype=np.int64)
    times = np.concatenate((frames * plant.mocap.period_ns, due, ticks))
    kinds = np.concatenate(
        (np.full(frames.size, CAPTURE), np.full(k.size, COMMAND), np.full(k.size, TICK))
    )
    index = np.concatenate((frames, k, k))
    sequence = np.concatenate((np.full(frames.size, -1), k, k))
    order = np.lexsort((kinds == COMMAND, sequence, times))
    times = times[order]
    nsteps = np.diff(times // step, prepend=plant.now_ns // step)
    return times, kinds[order], index[order], nsteps
