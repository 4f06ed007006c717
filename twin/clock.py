"""Clocks for real-time code: the monotonic wall clock, and a virtual clock that tests drive.

Real-time code (the QTM server, ``twin serve``, the robot server, the lab runner) reads time and
sleeps only through the :class:`Clock` it is given: ``now()`` [s] and ``now_ns()`` [ns] on the
clock's own monotonic timeline, ``await sleep(s)`` and ``await sleep_until(t)``. The asyncio
loop the code runs on keeps time too (``loop.time()``: ``call_later``, ``wait_for`` timeouts);
a clock and its loop agree by construction: :class:`WallClock` is ``time.monotonic``, as is
asyncio's default loop, and a :class:`VirtualClock` makes its own loop (``run(coro)``,
``new_event_loop()``) whose ``time()`` is the clock. :func:`require_loop_clock` checks it.

Virtual time works as trio's ``MockClock(autojump_threshold=0)``: time stands still while any
callback is ready or any socket has data; when every task waits and only timers remain, the
clock jumps to the next deadline. Real loopback sockets keep working: before a jump the loop
polls its selector without waiting, and on loopback a ``send`` has put the bytes in the peer's
receive queue by the time it returns. Work handed to a thread (``run_in_executor``, hence
``getaddrinfo``) freezes time until it is done: a thread takes no virtual time. ``advance(s)``
moves time on by hand (a stall: a tick that computes for 10 s). Code outside the loop (another
thread's sleeps, a child process) does not see virtual time: a test in virtual time keeps every
peer on the loop.
"""

from __future__ import annotations

import asyncio
import selectors
import time
from collections.abc import Coroutine
from typing import Any, Protocol, TypeVar, runtime_checkable

from twin.units import NS_PER_S

T = TypeVar("T")

__all__ = [
    "WALL", "Clock", "VirtualClock", "VirtualTimeLoop", "WallClock", "elapse", "loop_clock",
    "require_loop_clock",
]

BUSY_POLL_S = 0.01
"""Longest real wait of a virtual loop while a thread works (time does not move meanwhile) [s]."""
LOOP_AGREEMENT_S = 0.05
"""How far a loop's ``time()`` may be from the clock's ``now()`` for them to count as one [s]."""


@runtime_checkable
class Clock(Protocol):
    """What real-time code reads time and sleeps through."""

    def now(self) -> float:
        """Seconds on the clock's monotonic timeline [s]."""

    def now_ns(self) -> int:
        """The same instant in integer nanoseconds [ns]."""

    async def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` [s] (nothing for a value <= 0)."""

    async def sleep_until(self, t: float) -> None:
        """Wait until ``now() >= t`` [s]."""

    def run(self, coro: Coroutine[Any, Any, T]) -> T:
        """``asyncio.run`` on a loop whose time is this clock."""


class WallClock:
    """The monotonic wall clock (``time.monotonic``), the time of asyncio's default loop."""

    def now(self) -> float:
        return time.monotonic()

    def now_ns(self) -> int:
        return time.monotonic_ns()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds))

    async def sleep_until(self, t: float) -> None:
        await self.sleep(t - self.now())

    def run(self, coro: Coroutine[Any, Any, T]) -> T:
        return asyncio.run(coro)

    def __repr__(self) -> str:
        return "WallClock()"


WALL = WallClock()
"""The clock of every real run (the default wherever a clock is taken)."""


class VirtualClock:
    """Virtual monotonic time that jumps to the next deadline when every task waits.

    start_s: the reading at creation [s]. ``jumps`` counts the automatic jumps; ``advance``
    moves the time by hand. Time is kept in integer nanoseconds, so deadlines on a ns grid
    (``k T_c``) are met exactly.
    """

    def __init__(self, start_s: float = 0.0) -> None:
        self._ns = round(start_s * NS_PER_S)
        self.jumps = 0

    def now(self) -> float:
        return self._ns / NS_PER_S

    def now_ns(self) -> int:
        return self._ns

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` [s] >= 0 (what a blocking computation would take)."""
        if not seconds >= 0:
            raise ValueError(f"advance({seconds!r}): virtual time only moves forward")
        self._ns += round(seconds * NS_PER_S)

    def jump(self, seconds: float) -> None:
        """The loop's jump to its next timer, ``seconds`` [s] ahead (at least 1 ns)."""
        self._ns += max(1, round(seconds * NS_PER_S))
        self.jumps += 1

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(max(0.0, seconds))

    async def sleep_until(self, t: float) -> None:
        await self.sleep(t - self.now())

    def new_event_loop(self) -> VirtualTimeLoop:
        return VirtualTimeLoop(self)

    def run(self, coro: Coroutine[Any, Any, T]) -> T:
        with asyncio.Runner(loop_factory=self.new_event_loop) as runner:
            return runner.run(coro)

    def __repr__(self) -> str:
        return f"VirtualClock(now={self.now():.9f} s, jumps={self.jumps})"


class _JumpingSelector(selectors.DefaultSelector):
    """The loop's selector: a wait with a timeout becomes a poll, then a jump of the clock."""

    def __init__(self, loop: VirtualTimeLoop) -> None:
        super().__init__()
        self._loop = loop

    def select(self, timeout: float | None = None) -> list[tuple[Any, int]]:
        events = super().select(0)
        if events or timeout == 0:
            return events
        if self._loop.threads_busy:  # time stands still until the thread hands its result back
            return super().select(BUSY_POLL_S if timeout is None else min(timeout, BUSY_POLL_S))
        if timeout is None:  # no timer: only a socket or another thread can wake us
            return super().select(None)
        self._loop.clock.jump(timeout)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An asyncio loop whose ``time()`` is a :class:`VirtualClock` (see the module docstring)."""

    def __init__(self, clock: VirtualClock) -> None:
        self.clock = clock
        self._threads = 0
        super().__init__(_JumpingSelector(self))

    def time(self) -> float:
        return self.clock.now()

    @property
    def threads_busy(self) -> bool:
        return self._threads > 0

    def run_in_executor(self, executor: Any, func: Any, *args: Any) -> asyncio.Future:
        future = super().run_in_executor(executor, func, *args)
        self._threads += 1
        future.add_done_callback(self._thread_done)
        return future

    def _thread_done(self, _future: asyncio.Future) -> None:
        self._threads -= 1


def require_loop_clock(clock: Clock) -> None:
    """Raise ``RuntimeError`` unless the running loop keeps ``clock``'s time (timers such as
    ``wait_for`` and ``call_later`` follow the loop; readings and sleeps follow the clock)."""
    loop = asyncio.get_running_loop()
    if isinstance(loop, VirtualTimeLoop):
        agree = loop.clock is clock
    else:
        agree = not isinstance(clock, VirtualClock) and abs(loop.time() - clock.now()) <= (
            LOOP_AGREEMENT_S)
    if not agree:
        raise RuntimeError(f"{clock!r} is not the time of the running loop {loop!r}: run the "
                           "code with clock.run(...)")


def loop_clock() -> Clock:
    """The clock whose time the running asyncio loop keeps: its ``VirtualClock``, else
    ``WALL``."""
    loop = asyncio.get_running_loop()
    return loop.clock if isinstance(loop, VirtualTimeLoop) else WALL


async def elapse(seconds: float) -> None:
    """Let ``seconds`` [s] pass on the running loop's clock: at once in virtual time (the clock
    jumps when every task waits), for real on the wall clock. For code and tests that must let
    time go by (a stream runs for 0.3 s), never to wait for a condition that can be awaited."""
    await loop_clock().sleep(seconds)
