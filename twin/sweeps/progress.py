"""A one-line progress bar on stderr; silent when stderr is not a terminal."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

from twin.sweeps.execute import SweepProgress


def format_duration(seconds: float) -> str:
    """``75.2`` -> ``1:15``; ``3700`` -> ``1:01:40``."""
    seconds = max(0, round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def render(progress: SweepProgress, started_with: int, width: int = 30) -> str:
    """``[#####-----]  37/200  1 failed  0 breached  2.1 runs/s  ETA 1:17``.

    started_with: runs already in the table when this session began (not counted in the rate).
    """
    fraction = progress.done / progress.total if progress.total else 1.0
    filled = round(width * fraction)
    new = progress.done - started_with
    rate = new / progress.elapsed_s if progress.elapsed_s > 0 else 0.0
    remaining = progress.total - progress.done
    eta = format_duration(remaining / rate) if rate > 0 else "?"
    return (
        f"[{'#' * filled}{'-' * (width - filled)}] {progress.done}/{progress.total}"
        f"  {progress.failed} failed  {progress.breached} breached  {rate:.2f} runs/s  ETA {eta}"
    )


class ProgressBar:
    """Redraws at most ``max_hz`` times a second; ``enabled`` defaults to ``stream.isatty()``."""

    def __init__(
        self, started_with: int = 0, stream: TextIO | None = None, enabled: bool | None = None,
        max_hz: float = 5.0,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.started_with = started_with
        self._min_dt = 1.0 / max_hz
        self._last = -float("inf")
        self._drawn = False

    def __call__(self, row: Any, progress: SweepProgress) -> None:
        now = time.monotonic()
        if not self.enabled or (now - self._last < self._min_dt and progress.done < progress.total):
            return
        self._last = now
        self.stream.write("\r" + render(progress, self.started_with) + "\x1b[K")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
