"""One scenario run into a prepared run folder: the loop, its sinks, ``summary.json`` and figures.

Apart from ``run_folder`` (the folder, its sinks and its summary), so that the lab, which writes
run folders too, never loads the simulator.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from twin.errors import RunInterrupted
from twin.recording import run_folder
from twin.recording.run_folder import disk_verdict, write_summary
from twin.scenario import Scenario
from twin.sim.fleet import run_fleet
from twin.sim.loop import run_scenario


def execute(
    scenario: Scenario,
    out_dir: Path,
    record: bool,
    plot: bool = False,
    recorder: str = "inline",
    engine: str = "auto",
) -> dict[str, Any]:
    """Run a scenario into ``out_dir``: trace.csv (+ run.rrd, run.mcap), summary.json (+ PNGs);
    a fleet (``[[robots]]``): robots/<name>/trace.csv and fleet.csv instead of trace.csv.

    recorder: see ``run_sinks``. ``twin run`` passes ``"process"``; the default stays
        ``"inline"`` for callers that already keep every core busy (a sweep's workers), where
        a recorder process per run would only add its start-up and imports (about 0.7 s of CPU).
    engine: see ``run_scenario``.
    """
    try:
        if scenario.fleet is not None:  # several robots: one recording, a trace per robot
            sinks = run_folder.fleet_sinks(out_dir, record, scenario.fleet.names, recorder)
            result = run_fleet(scenario, sinks, engine)
        else:
            sinks = run_folder.run_sinks(out_dir, record, recorder)  # by attribute: tests
            result = run_scenario(scenario, sinks, engine)             # replace it
    except RunInterrupted as interrupted:
        write_summary(out_dir, disk_verdict(interrupted.result.summary))
        raise
    write_summary(out_dir, disk_verdict(result.summary))
    if plot:
        from twin.recording.plots import plot_run

        plot_run(out_dir)
    return result.summary
