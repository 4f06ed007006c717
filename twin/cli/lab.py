"""``twin lab``: the lab runner - stock qtm-rt frames, the offline controller, robot commands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from twin.cli import EXIT_INVALID, EXIT_OK
from twin.cli.common import add_scenario_arguments
from twin.cli.run import add_overwrite_argument, format_summary, verdict
from twin.endpoints import parse_endpoint
from twin.errors import ScenarioError
from twin.lab.fleet import member_configs
from twin.lab.robot_protocol import DEFAULT_ROBOT_PORT
from twin.lab.runner import LabConnectError, RunnerConfig, refuse_offline_only
from twin.lab.session import execute_fleet_lab, execute_lab
from twin.qtm.server import DEFAULT_QTM_PORT
from twin.recording.run_folder import prepare_run_dir
from twin.robot.hardware import MAX_SPEED_UNITS
from twin.scenario import Scenario, load_scenario


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "lab", help="run the controller on QTM frames and send wheel commands to the robot",
        description="The lab runner. Pointed at `twin serve` it is the dry-run; pointed at QTM "
        "and the robot it is the experiment. Interlocks: stale-frame watchdog, geofence "
        "([lab] keys of the scenario), wheel clamp, stop on Ctrl-C and on any error.",
    )
    add_scenario_arguments(parser)
    add_lab_arguments(parser)
    parser.add_argument("--qtm", required=True, metavar="HOST[:PORT]",
                        help=f"QTM RT server (port default {DEFAULT_QTM_PORT})")
    parser.add_argument("--robot", required=True, action="append", metavar="[NAME=]HOST[:PORT]",
                        help=f"robot command server (port default {DEFAULT_ROBOT_PORT}); a "
                        "fleet scenario: NAME=HOST[:PORT] once per robot of [[robots]]")
    parser.add_argument("--out", type=Path, help="run folder (default: logs/<name>-<UTC time>/)")
    add_overwrite_argument(parser)
    parser.add_argument("--no-expect", action="store_true", help="do not judge [expect]")
    parser.add_argument("--no-record", action="store_true", help="skip run.rrd and run.mcap")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.set_defaults(func=run)


def add_lab_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``twin lab`` and ``twin dryrun``."""
    parser.add_argument("--body", action="append", default=None, metavar="[NAME=]QTMNAME",
                        help="rigid-body name of the robot in QTM (default 'khepera'); a fleet: "
                        "NAME=QTMNAME for a robot whose body is not named as the robot")
    parser.add_argument("--target-body", default=None, metavar="NAME",
                        help="rigid-body name of the target in QTM: the controller ranges to "
                        "its measured position (lab.target_body; default: the scenario's fixed "
                        "H; twin dryrun names it 'target' when the target moves)")
    parser.add_argument("--max-wheel-units", type=int, default=MAX_SPEED_UNITS,
                        help=f"wheel clamp [speed units] (default {MAX_SPEED_UNITS})")
    parser.add_argument("--schedule", choices=("grid", "scenario"), default=None,
                        help="tick deadlines: the plain grid (twin lab default) or the offline "
                        "run's jittered ticks (twin dryrun default)")


def format_lab(summary: dict[str, Any]) -> str:
    """One line of the loop's own timing."""
    lab = summary.get("lab") or {}

    def ms(key: str) -> str:
        value = lab.get(key)
        return "n/a" if value is None else f"{1000 * value:.2f} ms"

    period = summary.get("loop_period_mean_s")
    return (f"  loop period {'n/a' if period is None else f'{1000 * period:.2f} ms'}"
            f" (std {1000 * (summary.get('loop_period_std_s') or 0):.2f} ms), tick late mean "
            f"{ms('tick_late_mean_s')} max {ms('tick_late_max_s')}, late ticks "
            f"{lab.get('late_ticks')}, skipped {lab.get('skipped_ticks')}, robot RTT "
            f"{ms('robot_rtt_mean_s')}; stop sent: {lab.get('stop_sent')}")


def refused_at_once(out: Path | None, overwrite: bool) -> bool:
    """Whether claiming ``out`` would be refused whatever the lab does (a file, or a non-empty
    folder without ``--overwrite``): then the refusal comes first, before any connection."""
    if out is None or not out.exists():
        return False
    return not out.is_dir() or (not overwrite and any(out.iterdir()))


def single_body(items: list[str] | None) -> str:
    """The one robot's ``--body`` (default ``"khepera"``); given twice or as NAME=... refused."""
    if not items:
        return "khepera"
    if len(items) > 1:
        raise ScenarioError("--body", items[1], "is given twice: one robot has one body")
    return items[0]


def named_items(items: list[str] | None, option: str, form: str) -> dict[str, str]:
    """``NAME=VALUE`` items of a fleet's ``option`` -> {NAME: VALUE}; ScenarioError for an item
    without a name or a name given twice."""
    named: dict[str, str] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name or not value.strip():
            raise ScenarioError(option, item, f"a fleet scenario needs {form}, one per robot")
        if name in named:
            raise ScenarioError(option, item, f"robot {name!r} is given twice")
        named[name] = value.strip()
    return named


def fleet_configs(args: argparse.Namespace, scenario: Scenario, base: RunnerConfig
                  ) -> dict[str, RunnerConfig]:
    """Each robot's ``RunnerConfig`` from ``--robot NAME=HOST[:PORT]`` and ``--body
    NAME=QTMNAME`` (``member_configs`` checks the names against the scenario's)."""
    robots = {name: parse_endpoint(endpoint, DEFAULT_ROBOT_PORT, f"--robot {name}")
              for name, endpoint in named_items(args.robot, "--robot",
                                                "NAME=HOST[:PORT]").items()}
    bodies = named_items(args.body, "--body", "NAME=QTMNAME")
    return member_configs(scenario, base, robots, bodies)


def lab_configs(args: argparse.Namespace, scenario: Scenario
                ) -> RunnerConfig | dict[str, RunnerConfig]:
    """The runner's settings: one ``RunnerConfig``, or one per robot of a fleet."""
    qtm_host, qtm_port = parse_endpoint(args.qtm, DEFAULT_QTM_PORT, "--qtm")
    if scenario.fleet is None:
        if len(args.robot) > 1:
            raise ScenarioError("--robot", args.robot[1], "is given twice: the scenario has one "
                                "robot (several need [[robots]])")
        robot_host, robot_port = parse_endpoint(args.robot[0], DEFAULT_ROBOT_PORT, "--robot")
        body = single_body(args.body)
    else:
        robot_host, robot_port, body = "127.0.0.1", DEFAULT_ROBOT_PORT, "khepera"
    base = RunnerConfig(qtm_host=qtm_host, qtm_port=qtm_port, robot_host=robot_host,
                        robot_port=robot_port, body=body, target_body=args.target_body,
                        max_wheel_units=args.max_wheel_units,
                        schedule=args.schedule or "grid")
    return base if scenario.fleet is None else fleet_configs(args, scenario, base)


def format_fleet(summary: dict[str, Any], out_dir: Path) -> str:
    """A fleet lab run: one line per robot, the measured closest pair, the folder."""
    fleet = summary.get("fleet") or {}
    lines = [f"{summary.get('scenario')} (seed {summary.get('seed')}), "
             f"{len(summary.get('robots') or {})} robots: run status {summary.get('status')}"
             + (f" - {summary['error']}" if summary.get("error") else "")]
    for name, robot in (summary.get("robots") or {}).items():
        lab = robot.get("lab") or {}
        lines.append(f"  {name}: {robot.get('status')}, closest approach "
                     f"{_m(robot.get('min_range_m'))}, safe {robot.get('safe')}, "
                     f"ticks {robot.get('ticks')}, skipped {lab.get('skipped_ticks')}, "
                     f"interlock {lab.get('interlock')}, stop sent {lab.get('stop_sent')}")
    lines.append(f"  closest robots (MoCap) {_m(fleet.get('min_robot_distance_m'))} "
                 f"{fleet.get('closest_pair')} at {_m(fleet.get('closest_time_s'), ' s')}, "
                 f"touched {fleet.get('touched')}")
    lines.append(f"  -> {out_dir}")
    return "\n".join(lines)


def _m(value: Any, unit: str = " m") -> str:
    return "n/a" if value is None else f"{value:.4f}{unit}"


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    refuse_offline_only(scenario)  # before any connection or folder
    config = lab_configs(args, scenario)
    claimed: list[Path] = []

    def claim() -> Path:  # once QTM and the robot answered: an unreachable lab writes nothing
        claimed.append(prepare_run_dir(scenario, args.out, overwrite=args.overwrite,
                                       command="twin lab"))
        return claimed[0]

    if refused_at_once(args.out, args.overwrite):  # bad input: refused before connecting
        claim()

    try:
        if isinstance(config, dict):
            summary = execute_fleet_lab(scenario, config, claim, record=not args.no_record)
        else:
            summary = execute_lab(scenario, config, claim, record=not args.no_record)
    except LabConnectError as error:
        print(f"twin lab: {error}", file=sys.stderr)
        return EXIT_INVALID
    out_dir = claimed[0]
    code = verdict(summary, not args.no_expect)
    if not args.quiet or code != EXIT_OK:
        stream = sys.stdout if code == EXIT_OK else sys.stderr
        if isinstance(config, dict):
            print(format_fleet(summary, out_dir), file=stream)
        else:
            print(format_summary(summary, out_dir, not args.no_expect), file=stream)
            print(format_lab(summary), file=stream)
    return code
