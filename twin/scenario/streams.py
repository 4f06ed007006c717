"""A run's random streams and its controller tick times, all from the scenario seed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RunGenerators:
    """Independent random streams of one run, derived from the scenario seed in a fixed order:
    children 0-3 of ``SeedSequence(seed)``. ``ranging`` (child 3, the radio's readings) came
    last, so the first three are those of runs before it existed."""

    mocap_noise: np.random.Generator
    mocap_dropout: np.random.Generator
    loop_jitter: np.random.Generator
    ranging: np.random.SeedSequence

    @classmethod
    def from_seed(cls, seed: int) -> RunGenerators:
        noise, dropout, jitter, ranging = np.random.SeedSequence(seed).spawn(4)
        return cls(
            np.random.default_rng(noise),
            np.random.default_rng(dropout),
            np.random.default_rng(jitter),
            ranging,
        )


def tick_times_ns(
    duration_ns: int, period_ns: int, jitter_ns: int, rng: np.random.Generator
) -> np.ndarray:
    """Controller tick times: k * period + U(-jitter, +jitter), first tick at 0, all < duration."""
    count = -(-duration_ns // period_ns)
    nominal = np.arange(count, dtype=np.int64) * period_ns
    offsets = np.rint(rng.uniform(-jitter_ns, jitter_ns, count)).astype(np.int64)
    offsets[0] = 0
    ticks = nominal + offsets
    return ticks[ticks < duration_ns]


def member_seed(seed: int, index: int) -> int:
    """Seed of robot ``index`` of a fleet that gives none (docs/fleet.md, "Seeds"):
    ``SeedSequence([seed, index]).generate_state(1, dtype=uint64)[0] % 2**63``, in [0, 2^63)."""
    state = np.random.SeedSequence([seed, index]).generate_state(1, dtype=np.uint64)
    return int(state[0]) % 2**63
