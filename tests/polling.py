"""Watching another process from a test: its files and its state can only be polled.

In-process real-time logic is tested in virtual time (``twin.clock``); what another process does
(a recorder child, a sweep's workers, a killed run's orphans) shows only in the files and the
``/proc`` entries it leaves, so these tests look again every ``every_s`` until it shows.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def poll_until(check: Callable[[], T], timeout_s: float, what: str,
               every_s: float = 0.05) -> T:
    """``check()`` again every ``every_s`` [s] until it returns something true, which is
    returned; ``AssertionError`` naming ``what`` after ``timeout_s`` [s]. ``check`` may raise
    to stop early (an assertion that the watched process is still alive)."""
    deadline = time.monotonic() + timeout_s
    while True:
        found = check()
        if found:
            return found
        if time.monotonic() >= deadline:
            raise AssertionError(f"{what}: not seen within {timeout_s} s")
        time.sleep(every_s)
