"""One lab run into a run folder: the connect phase, then the folder, the sinks, the loop and
its summary.

The connect phase comes first, so a QTM or robot that cannot be reached (or does not answer)
ends the command before a folder exists: nothing is written, nothing a previous run left is
replaced. SIGINT and SIGTERM cancel the run; its summary names the signal.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import signal
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from twin.clock import WALL, Clock
from twin.lab.lab_log import LabLog
from twin.lab.robot_client import send_stop_blocking
from twin.lab.runner import LabRunner, RunnerConfig
from twin.recording.csv_sink import CsvSink
from twin.recording.fleet_sinks import fleet_sink
from twin.recording.run_folder import recording_sinks, write_summary
from twin.scenario import Scenario
from twin.trace.columns import TraceSink

SIGNALS = {signal.SIGINT: "SIGINT, Ctrl-C", signal.SIGTERM: "SIGTERM"}
"""The signals that end a lab run, with the words its summary uses for them."""


def lab_sinks(out_dir: Path, record: bool) -> list[TraceSink]:
    """trace.csv, plus run.rrd and run.mcap unless ``record`` is False - as ``twin run``."""
    sinks: list[TraceSink] = [CsvSink(out_dir / "trace.csv", background=True)]
    if record:
        sinks.extend(recording_sinks(out_dir, background=True))
    return sinks


def fleet_recordings(out_dir: Path) -> list[TraceSink]:
    """A fleet lab run's run.rrd and run.mcap: one file each for every robot (a tree per robot),
    written on worker threads, as ``twin run`` writes a fleet's."""
    return [fleet_sink("fleet_rerun", out_dir / "run.rrd", background=True),
            fleet_sink("fleet_mcap", out_dir / "run.mcap", background=True)]


def execute_lab(scenario: Scenario, config: RunnerConfig, out_dir: Path | Callable[[], Path],
                record: bool, clock: Clock = WALL) -> dict[str, Any]:
    """Connect, then run the lab loop into the folder and write summary.json.

    out_dir: the run folder, or a function that claims it (called once the connect phase
    succeeded). ``LabConnectError`` when the connect phase fails (no folder claimed, no file
    written); ``KeyboardInterrupt`` after SIGINT or SIGTERM, the summary written first.
    """
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="%(asctime)s %(message)s")
    logging.getLogger("qtm_rt").setLevel(logging.CRITICAL)  # its connect errors: our one line
    runner = LabRunner(scenario, config, clock=clock)
    folder: list[Path] = []
    try:
        clock.run(_session(runner, out_dir, record, folder))
    except KeyboardInterrupt:
        if not runner.stop_sent and runner.robot is not None:
            send_stop_blocking(config.robot_host, config.robot_port)
        if runner.summary is not None and folder:
            write_summary(folder[0], runner.summary)
        raise
    write_summary(folder[0], runner.summary)
    return runner.summary


async def run_into(runner: LabRunner, out_dir: Path | Callable[[], Path], record: bool,
                   claimed: list[Path]) -> None:
    """On the running loop: the connect phase, then the folder (``out_dir`` or the folder it
    claims; appended to ``claimed`` at once), its sinks and replay log, and the run."""
    await runner.connect()
    claimed.append(out_dir() if callable(out_dir) else out_dir)
    runner.attach(lab_sinks(claimed[0], record), LabLog(claimed[0]))
    await runner.run()


def execute_fleet_lab(scenario: Scenario, configs: Mapping[str, RunnerConfig],
                      out_dir: Path | Callable[[], Path], record: bool,
                      clock: Clock = WALL) -> dict[str, Any]:
    """``execute_lab`` of a fleet (``twin.lab.fleet``): connect every robot, then each one's
    trace, recordings and replay log under ``robots/<name>/`` (with its own summary.json),
    ``fleet.csv`` and the fleet's summary.json in the folder. ``LabConnectError`` when a
    connect phase fails (no folder claimed); ``KeyboardInterrupt`` after SIGINT or SIGTERM
    (every robot stopped, the summaries written first)."""
    from twin.lab.fleet import ROBOTS_DIR, FleetLabRunner

    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="%(asctime)s %(message)s")
    logging.getLogger("qtm_rt").setLevel(logging.CRITICAL)
    fleet = FleetLabRunner(scenario, configs, clock=clock)
    folder: list[Path] = []

    def write_all() -> None:
        if not folder:
            return
        for member in fleet.members:
            if member.summary is not None:
                write_summary(folder[0] / ROBOTS_DIR / member.name, member.summary)
        if fleet.summary is not None:
            write_summary(folder[0], fleet.summary)

    try:
        clock.run(_session(fleet, out_dir, record, folder))
    except KeyboardInterrupt:
        for member, config in zip(fleet.members, configs.values(), strict=True):
            if not member.stop_sent and member.robot is not None:
                send_stop_blocking(config.robot_host, config.robot_port)
        write_all()
        raise
    write_all()
    return fleet.summary


async def fleet_run_into(fleet: Any, out_dir: Path | Callable[[], Path], record: bool,
                         claimed: list[Path], freeze_gc: bool = False) -> None:
    """``run_into`` of a ``FleetLabRunner``: connect all, claim the folder, attach, run.

    freeze_gc: before the loops start, collect and freeze what exists (``gc.freeze``), so the
    collector's full scans leave it out: measured on a fleet dry-run of two recorded robots, a
    full collection stopped both loops for 0.19-0.23 s (14-15 ticks skipped, 2 runs of 2); with
    the collector off, none. ``execute_fleet_lab`` (a process of its own) sets it; an
    in-process run (the tests) does not, so nothing it froze outlives it."""
    await fleet.connect()
    claimed.append(out_dir() if callable(out_dir) else out_dir)
    recordings = fleet_recordings(claimed[0]) if record else []
    fleet.attach(claimed[0], lambda folder: lab_sinks(folder, False), LabLog, recordings)
    if freeze_gc:
        gc.collect()
        gc.freeze()
    await fleet.run()


async def _session(runner: Any, out_dir: Path | Callable[[], Path], record: bool,
                   folder: list[Path]) -> None:
    """The run (a ``LabRunner`` or a ``FleetLabRunner``) on the loop; a signal cancels it and
    is named (then ``KeyboardInterrupt``)."""
    task = asyncio.current_task()
    loop = asyncio.get_running_loop()

    def interrupt(name: str) -> None:
        runner.interrupted_by = runner.interrupted_by or name
        task.cancel()

    installed = []
    for number, name in SIGNALS.items():
        with contextlib.suppress(ValueError, RuntimeError, NotImplementedError):  # not main
            previous = signal.getsignal(number)
            loop.add_signal_handler(number, interrupt, name)
            installed.append((number, previous))
    try:
        if isinstance(runner, LabRunner):
            await run_into(runner, out_dir, record, folder)
        else:
            await fleet_run_into(runner, out_dir, record, folder, freeze_gc=True)
    except asyncio.CancelledError:
        if runner.interrupted_by is None:
            raise
        raise KeyboardInterrupt(runner.interrupted_by) from None
    finally:
        for number, previous in installed:
            loop.remove_signal_handler(number)
            signal.signal(number, previous)
