"""The sinks of a fleet's run (docs/fleet.md): which class writes which file.

``fleet_sink(kind, path)`` builds one of the fleet kinds of ``recorder_wire.SINK_KINDS``; the
heavy modules (rerun, mcap) load only when their sink is built.
"""

from __future__ import annotations

from pathlib import Path

from twin.errors import SinkSpecError
from twin.trace.columns import TraceSink

FLEET_KINDS = ("fleet_csv", "fleet_rerun", "fleet_mcap")


def fleet_sink(kind: str, path: str | Path, *, background: bool = False) -> TraceSink:
    """``fleet_csv``: ``FleetCsvSink(path)`` (path: the run folder); ``fleet_rerun``:
    ``FleetRerunSink(path)`` (run.rrd); ``fleet_mcap``: ``FleetMcapSink(path)`` (run.mcap).
    background: the rerun and MCAP sinks write on worker threads."""
    if kind == "fleet_csv":
        from twin.recording.fleet_csv import FleetCsvSink

        return FleetCsvSink(path)
    if kind == "fleet_rerun":
        from twin.recording.rerun_fleet import FleetRerunSink

        return FleetRerunSink(path, background=background)
    if kind == "fleet_mcap":
        from twin.recording.mcap_fleet import FleetMcapSink

        return FleetMcapSink(path, background=background)
    raise SinkSpecError("kind", kind, f"must be one of {', '.join(FLEET_KINDS)}")
