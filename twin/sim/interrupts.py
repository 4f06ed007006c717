"""Ctrl-C held until the loop is at a safe point.

Python raises ``KeyboardInterrupt`` between any two bytecodes, so a Ctrl-C could land inside
the trace writer's block bookkeeping or a sink's write, leaving a half-moved block (rows counted
but not copied, a block sent twice). ``DeferredInterrupt`` turns SIGINT into a flag that the
loop reads at tick boundaries, where every row so far is whole; the loop then raises
``KeyboardInterrupt`` itself and the run ends the usual way (last flush, summary, sinks closed).
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType


class DeferredInterrupt:
    """Context manager: while active, SIGINT only sets ``requested``.

    Only installs itself in the main thread and over Python's default handler, so it leaves
    alone a worker that ignores SIGINT and an application's own handler.
    """

    def __init__(self) -> None:
        self.requested = False
        self._installed = False

    def __enter__(self) -> DeferredInterrupt:
        if (
            threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ):
            signal.signal(signal.SIGINT, self._request)
            self._installed = True
        return self

    def _request(self, signum: int, frame: FrameType | None) -> None:
        self.requested = True

    def raise_if_requested(self) -> None:
        """The safe point: raise ``KeyboardInterrupt`` if Ctrl-C came since the start."""
        if self.requested:
            raise KeyboardInterrupt

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, signal.default_int_handler)
            self._installed = False
