"""One lab run into a run folder: the lab runner's sinks, its loop, and its summary."""

from __future__ import annotations

import asyncio
import logging
import sys
from pathlib import Path
from typing import Any

from twin.lab.lab_log import LabLog
from twin.lab.robot_client import send_stop_blocking
from twin.lab.runner import LabRunner, RunnerConfig
from twin.recording.csv_sink import CsvSink
from twin.recording.run_folder import recording_sinks, write_summary
from twin.scenario import Scenario
from twin.trace.columns import TraceSink


def lab_sinks(out_dir: Path, record: bool) -> list[TraceSink]:
    """trace.csv, plus run.rrd and run.mcap unless ``record`` is False - as ``twin run``."""
    sinks: list[TraceSink] = [CsvSink(out_dir / "trace.csv", background=True)]
    if record:
        sinks.extend(recording_sinks(out_dir, background=True))
    return sinks


def execute_lab(scenario: Scenario, config: RunnerConfig, out_dir: Path,
                record: bool) -> dict[str, Any]:
    """Run the lab loop into ``out_dir`` and write summary.json; Ctrl-C still writes it."""
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="%(asctime)s %(message)s")
    runner = LabRunner(scenario, config, lab_sinks(out_dir, record), LabLog(out_dir))
    try:
        asyncio.run(runner.run())
    except KeyboardInterrupt:
        if not runner.stop_sent:
            send_stop_blocking(config.robot_host, config.robot_port)
        if runner.summary is not None:
            write_summary(out_dir, runner.summary)
        raise
    write_summary(out_dir, runner.summary)
    return runner.summary
