"""How regular a lab run's timing was, measured from its own logs (for the misfit message).

- send-interval jitter: the standard deviation of the intervals between the commands' send
  times around their median [s] (a loop at 50 Hz sends every 20 ms; a loaded PC late);
- round trips of ``E``: median and 95th percentile [s] (a stalled link or robot server);
- stalls: the fraction of the run's replay segments left out for a stall
  (``replay_sim.STALL_RTT_S`` / ``STALL_GAP_S``).

The run is called *jittery* when the send-interval sd exceeds ``JITTER_S`` or the 95th
percentile round trip exceeds the median by more than ``replay_sim.STALL_RTT_S``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from twin.fit.lab_run import LabRun
from twin.fit.replay_sim import STALL_RTT_S

JITTER_S = 0.002
"""Send-interval sd above which the commands' timing is called jittery [s]."""


@dataclass(frozen=True)
class Timing:
    """Measured timing of the runs (worst over the runs)."""

    send_interval_s: float
    send_jitter_s: float
    rtt_median_s: float
    rtt_p95_s: float
    rtt_jitter_s: float = 0.0
    """Robust sd of the round trips (0.7413 x IQR) [s]: how much the robot's handling of a
    command jittered (``calibrate.command_jitter_s``)."""

    @property
    def jittery(self) -> bool:
        return (self.send_jitter_s > JITTER_S
                or self.rtt_p95_s - self.rtt_median_s > STALL_RTT_S)

    def describe(self) -> str:
        """One clause with the measured numbers."""
        word = "jittered" if self.jittery else "was regular"
        return (f"the commands' timing {word} as measured: send interval "
                f"{1000 * self.send_interval_s:.1f} ms +- {1000 * self.send_jitter_s:.2f} ms "
                f"(sd), E round trip median {1000 * self.rtt_median_s:.1f} ms, 95th percentile "
                f"{1000 * self.rtt_p95_s:.1f} ms")

    def report(self) -> dict[str, float | bool]:
        return {"send_interval_s": self.send_interval_s, "send_jitter_s": self.send_jitter_s,
                "rtt_median_s": self.rtt_median_s, "rtt_p95_s": self.rtt_p95_s,
                "rtt_jitter_s": self.rtt_jitter_s, "jittery": self.jittery}


def measure_timing(runs: Sequence[LabRun]) -> Timing:
    """The timing figures, the worst run's for each."""
    figures = []
    for run in runs:
        intervals = np.diff(run.command_send_s)
        median = float(np.median(intervals)) if intervals.size else 0.0
        jitter = float(np.sqrt(np.mean((intervals - median) ** 2))) if intervals.size else 0.0
        rtt = run.reading_rtt_s
        q1, q3 = np.percentile(rtt, [25, 75])
        figures.append((median, jitter, float(np.median(rtt)), float(np.percentile(rtt, 95)),
                        0.7413 * float(q3 - q1)))
    return Timing(*(max(f[i] for f in figures) for i in range(5)))
