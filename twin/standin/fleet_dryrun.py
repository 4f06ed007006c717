"""The dry-run of a fleet scenario: ``twin serve`` (every robot in one ``FleetPlant``, one QTM
stand-in, one robot endpoint per robot) and the fleet lab runner (one QTM connection, one loop
per robot), against the offline fleet run.

Steps as the single dry-run (``twin.standin.dryrun``): (1) the offline fleet run into
``<out>/offline/`` (its summary.json only: each robot's figures under ``robots``); (2)
``twin serve`` as a child process (wall clock), or with a ``clock`` in this process on it
(virtual time, the Python robot endpoints); its truth per robot in
``<out>/twin/robots/<name>/truth.csv`` and
``serve.json``; (3) the fleet lab run into ``<out>/`` (``robots/<name>/`` per robot,
``fleet.csv``, the fleet summary.json); (4) ``<out>/dryrun.json``.

The checks, for EACH robot (``compare`` of the single dry-run, on that robot's lab summary, its
offline figures and its truth): its lab run ended normally and was safe, the twin's robot stayed
outside r_s, it entered the auxiliary circle if its offline run did, its closest approach to H
(truth) is within ``tolerance_m`` of the offline one. For the fleet: the closest centre distance
of two robots in the twin's truth (at every published frame) is within 2 ``tolerance_m`` of the
offline run's (sampled at every MoCap capture instant): a distance between two robots moves by
as much as both robots' own deviations together; the lab's measured one (MoCap) is reported
beside them.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from twin.clock import Clock
from twin.errors import DryRunError
from twin.lab.runner_config import RunnerConfig
from twin.scenario import Scenario
from twin.standin.dryrun import (
    DryRunOptions,
    ServeProcess,
    compare,
    format_report,
    lab_config,
    read_truth,
    serve_in_process,
    write_report,
)

__all__ = ["fleet_truth", "format_fleet_report", "run_fleet_dryrun"]


def offline_fleet_run(scenario: Scenario, out_dir: Path) -> dict[str, Any]:
    """The offline fleet run (``run_fleet``, the Python loop): its summary.json in ``out_dir``
    (each robot's figures under ``robots``, the pair distances under ``fleet``)."""
    from twin.recording.run_folder import write_summary
    from twin.sim.fleet import run_fleet

    out_dir.mkdir(parents=True, exist_ok=True)
    summary = run_fleet(scenario, []).summary
    write_summary(out_dir, summary)
    return summary


def fleet_lab_configs(scenario: Scenario, options: DryRunOptions, qtm: tuple[str, int],
                      robots: dict[str, tuple[str, int]]) -> dict[str, RunnerConfig]:
    """Each robot's runner settings against the stand-in: its endpoint, its body (its name)."""
    from twin.lab.fleet import member_configs

    base = replace(lab_config(options, qtm, next(iter(robots.values()))), body="khepera")
    missing = [n for n in scenario.fleet.names if n not in robots]
    if missing:
        raise DryRunError(f"twin serve announced no endpoint for robot {missing[0]!r}")
    return member_configs(scenario, base, robots)


def fleet_in_process(scenario: Scenario, options: DryRunOptions, out_dir: Path,
                     clock: Clock) -> dict[str, Any]:
    """``twin serve`` and the fleet lab run of ``scenario`` in this process on ``clock``; the
    truth goes to ``out_dir/twin/``. Returns the fleet summary (written with each robot's)."""
    from twin.lab.fleet import FleetLabRunner
    from twin.lab.session import fleet_run_into

    async def run_fleet_lab(server: Any) -> FleetLabRunner:
        robots = {name: ("127.0.0.1", port) for name, port in server.robot_ports.items()}
        fleet = FleetLabRunner(scenario, fleet_lab_configs(
            scenario, options, ("127.0.0.1", server.qtm_port), robots), clock=clock)
        await fleet_run_into(fleet, out_dir, options.record, [])
        return fleet

    fleet = serve_in_process(scenario, options, out_dir, clock, run_fleet_lab)
    write_fleet_summaries(out_dir, fleet)
    return fleet.summary


def write_fleet_summaries(out_dir: Path, fleet: Any) -> None:
    """Each robot's summary.json in ``robots/<name>/`` and the fleet's in ``out_dir``."""
    from twin.lab.fleet import ROBOTS_DIR
    from twin.recording.run_folder import write_summary

    for member in fleet.members:
        if member.summary is not None:
            write_summary(out_dir / ROBOTS_DIR / member.name, member.summary)
    write_summary(out_dir, fleet.summary)


def fleet_over_processes(scenario: Scenario, options: DryRunOptions, out_dir: Path
                         ) -> dict[str, Any]:
    """``twin serve`` as a child process (wall clock) and the fleet lab run in this one."""
    from twin.lab.session import execute_fleet_lab

    serve = ServeProcess(options, out_dir / "twin", None)
    try:
        qtm_host, qtm_port, _rh, _rp = serve.wait_ready()
        configs = fleet_lab_configs(scenario, options, (qtm_host, qtm_port), serve.robots)
        return execute_fleet_lab(scenario, configs, out_dir, record=options.record)
    finally:
        serve.stop()


def fleet_truth(twin_dir: Path, names: tuple[str, ...]) -> dict[str, dict[str, list[float]]]:
    """Each robot's ``truth.csv`` columns (``robots/<name>/truth.csv`` under ``twin_dir``)."""
    from twin.standin.serve import FLEET_TRUTH_DIR

    return {name: read_truth(twin_dir / FLEET_TRUTH_DIR / name / "truth.csv") for name in names}


def truth_min_distance(truth: dict[str, dict[str, list[float]]]) -> float | None:
    """The closest centre distance [m] of two robots over the published frames of the truth
    (rows of one index are one frame's capture instant for every robot)."""
    names = [n for n in truth if truth[n].get("x_m")]
    if len(names) < 2:
        return None
    rows = min(len(truth[n]["x_m"]) for n in names)
    best = math.inf
    for a, b in itertools.combinations(names, 2):
        ta, tb = truth[a], truth[b]
        for k in range(rows):
            best = min(best, math.hypot(ta["x_m"][k] - tb["x_m"][k], ta["y_m"][k] - tb["y_m"][k]))
    return best if math.isfinite(best) else None


def fleet_compare(scenario: Scenario, lab: dict[str, Any], offline: dict[str, Any],
                  truth: dict[str, dict[str, list[float]]], tolerance_m: float
                  ) -> dict[str, Any]:
    """The fleet dry-run report: each robot's single-robot comparison, and the robots'
    closest distance (truth vs offline, lab's MoCap beside)."""
    robots = {}
    for member in scenario.fleet.members:
        name = member.name
        robots[name] = compare(member.scenario, (lab.get("robots") or {}).get(name) or {},
                               (offline.get("robots") or {}).get(name) or {},
                               truth.get(name) or {}, tolerance_m)
    truth_min = truth_min_distance(truth)
    off_min = (offline.get("fleet") or {}).get("min_robot_distance_m")
    lab_min = (lab.get("fleet") or {}).get("min_robot_distance_m")
    delta = None if truth_min is None or off_min is None else truth_min - off_min
    pair_tolerance_m = 2 * tolerance_m  # each robot's own deviation adds (triangle inequality)
    fleet_check = {"rule": f"closest robot distance (truth) within {pair_tolerance_m:g} m "
                           f"(2 x {tolerance_m:g} m) of offline",
                   "pass": delta is not None and abs(delta) <= pair_tolerance_m, "value": delta}
    checks = [dict(c, robot=name) for name, r in robots.items() for c in r["checks"]]
    checks.append(dict(fleet_check, robot=None))
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "duration_s": scenario.duration_s,
        "tolerance_m": tolerance_m,
        "robots": robots,
        "fleet": {"min_robot_distance_m": {"lab_mocap": lab_min, "offline": off_min,
                                           "twin_truth": truth_min},
                  "closest_pair": {"lab_mocap": (lab.get("fleet") or {}).get("closest_pair"),
                                   "offline": (offline.get("fleet") or {}).get("closest_pair")},
                  "check": fleet_check},
        "checks": checks,
        "pass": all(c["pass"] for c in checks),
    }


def run_fleet_dryrun(scenario: Scenario, options: DryRunOptions, out_dir: Path,
                     clock: Clock | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """``run_dryrun`` of a fleet scenario (module docstring): (fleet lab summary, report)."""
    offline = offline_fleet_run(scenario, out_dir / "offline")
    if clock is not None:
        lab = fleet_in_process(scenario, options, out_dir, clock)
    else:
        lab = fleet_over_processes(scenario, options, out_dir)
    truth = fleet_truth(out_dir / "twin", scenario.fleet.names)
    report = fleet_compare(scenario, lab, offline, truth, options.tolerance_m)
    write_report(out_dir, report)
    return lab, report


def format_fleet_report(report: dict[str, Any]) -> str:
    """Each robot's comparison table, then the robots' closest distance."""
    lines = [f"dry-run {report['scenario']} (seed {report['seed']}, {report['duration_s']:g} s, "
             f"{len(report['robots'])} robots): {'PASS' if report['pass'] else 'FAIL'}"]
    for name, robot in report["robots"].items():
        lines.append(f" robot {name}:")
        lines.extend("  " + line for line in format_report(robot).splitlines()[1:])
    distance = report["fleet"]["min_robot_distance_m"]
    check = report["fleet"]["check"]

    def cell(value: Any) -> str:
        return "n/a" if value is None else f"{value:.4f} m"

    lines.append(f" closest robots: lab (MoCap) {cell(distance['lab_mocap'])}, offline "
                 f"{cell(distance['offline'])}, twin truth {cell(distance['twin_truth'])}")
    lines.append(f"  [{'pass' if check['pass'] else 'FAIL'}] {check['rule']} (value: "
                 f"{cell(check['value'])})")
    return "\n".join(lines)
