"""One robot's view of a fleet's sink: what its ``TraceWriter`` writes into, tagged with its
name (docs/fleet.md). The offline fleet loop and the lab's fleet runner both use it."""

from __future__ import annotations

import dataclasses
from typing import Any

from twin.trace.columns import RunInfo, TraceBlock, TraceSink


class RobotChannel:
    """A fleet sink as one robot's ``TraceWriter`` sees it: its blocks are tagged with the
    robot's name (``TraceBlock.robot``); the fleet opens and closes the sink itself, once, with
    the fleet's ``RunInfo`` and summary."""

    def __init__(self, sink: TraceSink, name: str) -> None:
        self.sink, self.name = sink, name

    def open(self, info: RunInfo) -> None:  # the fleet's info was sent already
        pass

    def write(self, block: TraceBlock) -> None:
        self.sink.write(dataclasses.replace(block, robot=self.name))

    def close(self, summary: Any) -> None:  # the fleet closes it with the fleet summary
        pass
