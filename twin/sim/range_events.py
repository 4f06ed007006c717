"""The radio's readings in the offline schedule: one capture event per reading, at its instant."""

from __future__ import annotations

import numpy as np

RANGE = 3
"""Event kind of a radio reading's capture (after ``schedule``'s CAPTURE, COMMAND, TICK)."""


def with_range_captures(
    schedule: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    capture_ns: np.ndarray,
    step_ns: int,
    start_ns: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``loop_schedule``'s arrays with a RANGE event for reading n at ``capture_ns[n]`` [ns].

    A reading is taken from the pose (and the target body's position, ``closed_loop``) of the
    physics step at or before its instant, as a MoCap frame is; at one instant it comes before
    every other event (a tick there can use it). The physics steps before each event are
    recomputed from ``start_ns`` on the ``step_ns`` grid.
    """
    times, kinds, indices, _ = schedule
    capture_ns = np.asarray(capture_ns, dtype=np.int64)
    merged = np.concatenate((capture_ns, times))
    order = np.argsort(merged, kind="stable")
    times = merged[order]
    kinds = np.concatenate((np.full(capture_ns.size, RANGE), kinds))[order]
    indices = np.concatenate((np.arange(capture_ns.size, dtype=np.int64), indices))[order]
    nsteps = np.diff(times // step_ns, prepend=start_ns // step_ns)
    return times, kinds, indices, nsteps
