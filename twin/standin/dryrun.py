"""The dry-run: ``twin serve`` and ``twin lab`` on loopback in real time, against the offline run.

Steps: (1) the offline run of the same scenario into ``<out>/offline/`` (before anything runs
in real time, so it does not steal CPU from the loop); (2) ``twin serve`` as a child process on
free loopback ports, writing its ground truth to ``<out>/twin/``; (3) the lab runner in this
process into ``<out>/`` (summary.json, trace.csv, run.rrd, run.mcap, as ``twin run`` writes
them) with the offline run's tick schedule; (4) the comparison, ``<out>/dryrun.json``.

The checks: the twin's robot stayed outside r_s (truth) and the lab run was safe and ended
normally; it entered the auxiliary circle if the offline run did; its closest approach (truth)
is within ``tolerance_m`` of the offline one.

With a ``clock`` (``run_dryrun(..., clock=VirtualClock())``) steps (2) and (3) run in this
process on that clock instead, both on one loop over loopback sockets: in virtual time the
dry-run is deterministic and takes the CPU time of its computation, not ``duration_s`` (the
tests use it; ``twin dryrun`` is the real-time run). The robot endpoint is then the Python one.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import dataclasses
import itertools
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from twin.clock import Clock
from twin.errors import DryRunError
from twin.lab.runner import RunnerConfig
from twin.recording.csv_sink import CsvSink
from twin.scenario import Scenario
from twin.scenario.overrides import UNSET_PREFIX
from twin.sim.loop import run_scenario

READY = re.compile(r"ready qtm=(?P<qh>\S+):(?P<qp>\d+) robot=(?P<rh>\S+):(?P<rp>\d+)")
ROBOT_LINE = re.compile(r"twin serve: robot (?P<name>\S+)=(?P<host>\S+):(?P<port>\d+)$")
"""A fleet's robot endpoint line of ``twin serve`` (one per robot, before the ready line)."""
SERVE_START_TIMEOUT_S = 30.0

T = TypeVar("T")

SERVE_LINGER_S = 0.5


@dataclass(frozen=True)
class DryRunOptions:
    """What ``twin dryrun`` was asked: scenario file and overrides (passed on to ``twin
    serve`` verbatim), closest-approach tolerance [m], whether to write run.rrd / run.mcap;
    ``target_body``: the target's body name, streamed by the stand-in and read by the lab runner
    (``lab.target_body``; None: not tracked, unless the target moves, ``with_target_body``)."""

    scenario_path: str
    overrides: tuple[str, ...]
    tolerance_m: float = 0.02
    record: bool = True
    body: str = "khepera"
    max_wheel_units: int = 1200
    schedule: str = "scenario"
    robot_server: str = "python"
    target_body: str | None = None


def with_target_body(options: DryRunOptions, scenario: Scenario) -> DryRunOptions:
    """``options`` with the target's body named when the scenario's target moves (the lab can
    range to a moving H only through the MoCap; ``DEFAULT_TARGET_BODY``)."""
    from twin.scenario.target_motion import target_path
    from twin.standin.serve import DEFAULT_TARGET_BODY

    if options.target_body is None and target_path(scenario).moving:
        return dataclasses.replace(options, target_body=DEFAULT_TARGET_BODY)
    return options


def offline_run(scenario: Scenario, out_dir: Path) -> dict[str, Any]:
    """The offline reference: trace.csv and summary.json in ``out_dir``."""
    from twin.recording.run_folder import write_summary

    out_dir.mkdir(parents=True, exist_ok=True)
    summary = run_scenario(scenario, [CsvSink(out_dir / "trace.csv")]).summary
    write_summary(out_dir, summary)
    return summary


def override_argv(items: Sequence[str]) -> list[str]:
    """The command-line options that give a child ``twin`` the same override items, in order:
    ``--set KEY=VALUE`` or ``--unset KEY`` (``--overrides`` files are already items)."""
    argv: list[str] = []
    for item in items:
        if item.startswith(UNSET_PREFIX):
            argv += ["--unset", item[len(UNSET_PREFIX):]]
        else:
            argv += ["--set", item]
    return argv


class ServeProcess:
    """``twin serve`` as a child process; its stdout is parsed for the ports, stderr goes to a
    log file."""

    def __init__(self, options: DryRunOptions, twin_dir: Path, body: str | None) -> None:
        twin_dir.mkdir(parents=True, exist_ok=True)
        argv = [sys.executable, "-c", "import sys; from twin.cli import main; "
                "sys.exit(main())", "serve", options.scenario_path]
        argv += override_argv(options.overrides)
        argv += ["--host", "127.0.0.1", "--qtm-port", "0", "--robot-port", "0",
                 "--linger-s", str(SERVE_LINGER_S), "--truth", str(twin_dir / "truth.csv"),
                 "--robot-server", options.robot_server]
        if body is not None:  # a fleet's bodies are named as its robots
            argv += ["--body", body]
        if options.target_body:
            argv += ["--target-body", options.target_body]
        self.log_path = twin_dir / "serve.log"
        self._log = self.log_path.open("w", encoding="utf-8")
        self.process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._log,
                                        text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.stdout_lines: list[str] = []
        self._ready = threading.Event()
        self.ports: tuple[str, int, str, int] | None = None
        self.robots: dict[str, tuple[str, int]] = {}
        """A fleet's robot endpoints, name -> (host, port), from its robot lines."""
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.stdout_lines.append(line.rstrip("\n"))
            robot = ROBOT_LINE.search(line.rstrip("\n"))
            if robot and self.ports is None:
                self.robots[robot["name"]] = (robot["host"], int(robot["port"]))
            match = READY.search(line)
            if match and self.ports is None:
                self.ports = (match["qh"], int(match["qp"]), match["rh"], int(match["rp"]))
                self._ready.set()
        self._ready.set()

    def wait_ready(self, timeout_s: float = SERVE_START_TIMEOUT_S) -> tuple[str, int, str, int]:
        self._ready.wait(timeout_s)
        if self.ports is None:
            self.stop()
            log = self.log_path.read_text(encoding="utf-8")[-2000:]
            raise DryRunError(f"twin serve did not start within {timeout_s:g} s:\n{log}")
        return self.ports

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """Wait for the natural end (scenario over + linger), else SIGINT, else kill."""
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.send_signal(signal.SIGINT)
        try:
            return self.process.wait(5.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            return self.process.wait(5.0)
        finally:
            with contextlib.suppress(Exception):
                self._log.close()


def read_truth(path: Path) -> dict[str, list[float]]:
    """Columns of ``truth.csv`` as lists of floats (empty dict if the file is missing)."""
    if not path.exists():
        return {}
    with path.open(encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    return {name: [float(row[i]) for row in body] for i, name in enumerate(header)}


def _delta(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def compare(scenario: Scenario, lab: dict[str, Any], offline: dict[str, Any],
            truth: dict[str, list[float]], tolerance_m: float) -> dict[str, Any]:
    """The dry-run report: lab vs offline figures and the pass/fail checks."""
    r_s, r_a = scenario.circles.safety_m, scenario.circles.auxiliary_m
    ranges = truth.get("range_m", [])
    truth_min = min(ranges) if ranges else None
    truth_entries = _entries(ranges, r_a)
    off_min = offline.get("min_range_m")
    keys = ("min_range_m", "aux_entries", "converged", "converged_at_s", "final_range_m",
            "loop_period_mean_s", "loop_period_std_s", "loop_period_max_s", "watchdog_stops",
            "stale_frames")
    figures = {k: {"lab": lab.get(k), "offline": offline.get(k)} for k in keys}
    figures["min_range_m"]["twin_truth"] = truth_min
    figures["aux_entries"]["twin_truth"] = truth_entries
    checks = [
        _check("the lab run ended normally", lab.get("status") == "ok", lab.get("error")),
        _check("safe: the twin's robot stayed outside r_s",
               truth_min is not None and truth_min >= r_s and bool(lab.get("safe")), truth_min),
        _check("entered the auxiliary circle as offline did",
               (truth_entries or 0) >= 1 or not (offline.get("aux_entries") or 0), truth_entries),
        _check(f"closest approach within {tolerance_m:g} m of offline",
               truth_min is not None and off_min is not None
               and abs(truth_min - off_min) <= tolerance_m, _delta(truth_min, off_min)),
    ]
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "duration_s": scenario.duration_s,
        "tolerance_m": tolerance_m,
        "figures": figures,
        "closest_approach_delta_m": _delta(truth_min, off_min),
        "lab_timing": lab.get("lab"),
        "checks": checks,
        "pass": all(c["pass"] for c in checks),
        "notes": [] if checks[-1]["pass"] else _timing_notes(figures["loop_period_std_s"]),
    }


JITTER_MARGIN = 1.25
"""A lab loop whose period std exceeds the offline model's by this factor ran on a busier
clock than the scenario describes."""


def _timing_notes(std: dict[str, Any]) -> list[str]:
    """Why the closest approach may differ: the lab loop's timing was not the scenario's."""
    lab, offline = std.get("lab"), std.get("offline")
    if lab is None or offline is None or not lab > JITTER_MARGIN * offline:
        return []
    return [f"the lab loop's period std was {1000 * lab:.2f} ms against {1000 * offline:.2f} ms "
            "in the offline model: the paper's Euler range-rate is sensitive to loop timing "
            "(README, 'What the twin found'); a loaded PC moves the closest approach. Run on a "
            "quieter machine, or model the jitter (controller.jitter_s)."]


def _check(rule: str, ok: bool, value: Any) -> dict[str, Any]:
    return {"rule": rule, "pass": bool(ok), "value": value}


def _entries(ranges: Sequence[float], radius: float) -> int | None:
    if not ranges:
        return None
    inside = [r < radius for r in ranges]
    return int(inside[0]) + sum(1 for a, b in itertools.pairwise(inside) if b and not a)


def format_report(report: dict[str, Any]) -> str:
    """The dry-run's comparison as a short table."""
    lines = [f"dry-run {report['scenario']} (seed {report['seed']}, "
             f"{report['duration_s']:g} s): {'PASS' if report['pass'] else 'FAIL'}",
             f"  {'':24s} {'lab':>12s} {'offline':>12s} {'twin truth':>12s}"]
    for key, row in report["figures"].items():
        lines.append(f"  {key:24s} {_cell(row.get('lab')):>12s} {_cell(row.get('offline')):>12s}"
                     f" {_cell(row.get('twin_truth', '')):>12s}")
    for check in report["checks"]:
        lines.append(f"  [{'pass' if check['pass'] else 'FAIL'}] {check['rule']}"
                     f" (value: {_cell(check['value'])})")
    lines.extend(f"  note: {note}" for note in report.get("notes", ()))
    return "\n".join(lines)


def _cell(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4f}" if math.isfinite(value) else "n/a"
    return str(value)


def lab_config(options: DryRunOptions, qtm: tuple[str, int], robot: tuple[str, int]
               ) -> RunnerConfig:
    """The lab runner's settings of a dry-run against the stand-in at ``qtm`` and ``robot``."""
    return RunnerConfig(qtm_host=qtm[0], qtm_port=qtm[1], robot_host=robot[0],
                        robot_port=robot[1], body=options.body,
                        target_body=options.target_body,
                        max_wheel_units=options.max_wheel_units, schedule=options.schedule)


def serve_in_process(served: Scenario, options: DryRunOptions, out_dir: Path, clock: Clock,
                     lab: Callable[[Any], Awaitable[T]], **serve_fields: Any) -> T:
    """``twin serve`` of ``served`` (``ServeConfig`` on free loopback ports, with
    ``serve_fields``) and ``lab(server)`` (the lab run against it), both in this process on
    ``clock``; the server's truth goes to ``out_dir/twin/truth.csv``. Returns what ``lab``
    returned (its runner)."""
    from twin.standin.serve import ServeConfig, TwinServer

    async def both() -> T:
        server = TwinServer(served, ServeConfig(qtm_port=0, robot_port=0,
                                                target_body=options.target_body,
                                                linger_s=SERVE_LINGER_S, **serve_fields), clock)
        await server.start()
        try:
            serving = asyncio.get_running_loop().create_task(server.run())
            runner = await lab(server)
            await serving
        finally:
            await server.close()
            server.write_truth(out_dir / "twin" / "truth.csv")
        return runner

    (out_dir / "twin").mkdir(parents=True, exist_ok=True)
    return clock.run(both())


def lab_in_process(served: Scenario, lab: Scenario, options: DryRunOptions, out_dir: Path,
                   clock: Clock) -> dict[str, Any]:
    """``twin serve`` of ``served`` and a lab run of ``lab`` into ``out_dir``, both in this
    process on ``clock`` (one loop, loopback sockets); the truth goes to ``out_dir/twin/``.
    Returns the lab summary (also written as summary.json)."""
    from twin.lab.runner import LabRunner
    from twin.lab.session import run_into
    from twin.recording.run_folder import write_summary

    async def run_lab(server: Any) -> LabRunner:
        runner = LabRunner(lab, lab_config(options, ("127.0.0.1", server.qtm_port),
                                           ("127.0.0.1", server.robot_port)), clock=clock)
        await run_into(runner, out_dir, options.record, [])
        return runner

    runner = serve_in_process(served, options, out_dir, clock, run_lab, body=options.body)
    write_summary(out_dir, runner.summary)
    return runner.summary


def write_report(out_dir: Path, report: dict[str, Any]) -> None:
    """``out_dir/dryrun.json``: the report, with the stand-in's ``twin/serve.json`` under
    ``serve`` when it wrote one (``report`` gains that key)."""
    serve_json = out_dir / "twin" / "serve.json"
    if serve_json.exists():
        report["serve"] = json.loads(serve_json.read_text(encoding="utf-8"))
    (out_dir / "dryrun.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")


def run_dryrun(scenario: Scenario, options: DryRunOptions, out_dir: Path,
               clock: Clock | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Offline run, then serve + lab in real time (``twin serve`` a child process), or with a
    ``clock`` both in this process on it; returns (lab summary, dry-run report)."""
    from twin.lab.session import execute_lab

    options = with_target_body(options, scenario)
    if scenario.fleet is not None:
        from twin.standin.fleet_dryrun import run_fleet_dryrun

        return run_fleet_dryrun(scenario, options, out_dir, clock)
    offline = offline_run(scenario, out_dir / "offline")
    if clock is not None:
        lab = lab_in_process(scenario, scenario, options, out_dir, clock)
    else:
        serve = ServeProcess(options, out_dir / "twin", options.body)
        try:
            qtm_host, qtm_port, robot_host, robot_port = serve.wait_ready()
            config = lab_config(options, (qtm_host, qtm_port), (robot_host, robot_port))
            lab = execute_lab(scenario, config, out_dir, record=options.record)
        finally:
            serve.stop()
    truth = read_truth(out_dir / "twin" / "truth.csv")
    report = compare(scenario, lab, offline, truth, options.tolerance_m)
    write_report(out_dir, report)
    return lab, report
