"""``twin dryrun``: ``twin serve`` + ``twin lab`` on loopback in real time, vs the offline run."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twin.cli import EXIT_FAILED, EXIT_OK
from twin.cli.common import add_scenario_arguments
from twin.cli.lab import add_lab_arguments, format_fleet, format_lab, single_body
from twin.cli.run import add_overwrite_argument, format_summary, prepare_run_dir, verdict
from twin.errors import ScenarioError
from twin.lab.runner import refuse_offline_only
from twin.scenario import load_scenario
from twin.standin.dryrun import DryRunOptions, format_report, run_dryrun
from twin.standin.fleet_dryrun import format_fleet_report
from twin.standin.robot_server import ROBOT_SERVERS


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "dryrun", help="run serve + lab on loopback in real time and compare with offline",
        description="Start `twin serve` and the lab runner on loopback, run the scenario in "
        "real time (it takes duration_s of wall time) and compare closest approach, entries, "
        "convergence and loop timing with the offline run. Writes the lab run folder (as "
        "`twin run`), offline/, twin/ and dryrun.json.",
    )
    add_scenario_arguments(parser)
    add_lab_arguments(parser)
    parser.add_argument("--out", type=Path, help="run folder (default: logs/<name>-<UTC time>/)")
    add_overwrite_argument(parser)
    parser.add_argument("--no-expect", action="store_true", help="do not judge [expect]")
    parser.add_argument("--no-record", action="store_true", help="skip run.rrd and run.mcap")
    parser.add_argument("--tolerance-m", type=float, default=0.02,
                        help="allowed closest-approach difference to offline [m] (default 0.02)")
    parser.add_argument("--robot-server", choices=ROBOT_SERVERS, default="python",
                        help="the twin's robot endpoint: Python (default) or the robot's own "
                        "C server on the libkhepera shim (robot/, `make -C robot host`)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    refuse_offline_only(scenario)  # before any connection or folder
    if not args.tolerance_m > 0:
        raise ScenarioError("--tolerance-m", args.tolerance_m, "must be a positive length [m]")
    if scenario.fleet is not None and args.body:
        raise ScenarioError("--body", args.body[0], "is for one robot: the stand-in names a "
                            f"fleet's bodies as its robots ({', '.join(scenario.fleet.names)})")
    options = DryRunOptions(
        scenario_path=str(args.scenario), overrides=tuple(args.overrides),
        tolerance_m=args.tolerance_m, record=not args.no_record, body=single_body(args.body),
        max_wheel_units=args.max_wheel_units, schedule=args.schedule or "scenario",
        robot_server=args.robot_server, target_body=args.target_body,
    )
    out_dir = prepare_run_dir(scenario, args.out, overwrite=args.overwrite,
                              command="twin dryrun")
    lab, report = run_dryrun(scenario, options, out_dir)
    code = verdict(lab, not args.no_expect)
    if not report["pass"]:
        code = EXIT_FAILED
    if not args.quiet or code != EXIT_OK:
        stream = sys.stdout if code == EXIT_OK else sys.stderr
        if scenario.fleet is not None:
            print(format_fleet(lab, out_dir), file=stream)
            print(format_fleet_report(report), file=stream)
        else:
            print(format_summary(lab, out_dir, not args.no_expect), file=stream)
            print(format_lab(lab), file=stream)
            print(format_report(report), file=stream)
    return code
