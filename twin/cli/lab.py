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
from twin.lab.robot_protocol import DEFAULT_ROBOT_PORT
from twin.lab.runner import LabConnectError, RunnerConfig, refuse_offline_only
from twin.lab.session import execute_lab
from twin.qtm.server import DEFAULT_QTM_PORT
from twin.recording.run_folder import prepare_run_dir
from twin.robot.hardware import MAX_SPEED_UNITS
from twin.scenario import load_scenario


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
    parser.add_argument("--robot", required=True, metavar="HOST[:PORT]",
                        help=f"robot command server (port default {DEFAULT_ROBOT_PORT})")
    parser.add_argument("--out", type=Path, help="run folder (default: logs/<name>-<UTC time>/)")
    add_overwrite_argument(parser)
    parser.add_argument("--no-expect", action="store_true", help="do not judge [expect]")
    parser.add_argument("--no-record", action="store_true", help="skip run.rrd and run.mcap")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.set_defaults(func=run)


def add_lab_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``twin lab`` and ``twin dryrun``."""
    parser.add_argument("--body", default="khepera", help="rigid-body name of the robot in QTM")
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


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    refuse_offline_only(scenario)  # before any connection or folder
    qtm_host, qtm_port = parse_endpoint(args.qtm, DEFAULT_QTM_PORT, "--qtm")
    robot_host, robot_port = parse_endpoint(args.robot, DEFAULT_ROBOT_PORT, "--robot")
    config = RunnerConfig(qtm_host=qtm_host, qtm_port=qtm_port, robot_host=robot_host,
                          robot_port=robot_port, body=args.body,
                          target_body=args.target_body, max_wheel_units=args.max_wheel_units,
                          schedule=args.schedule or "grid")
    claimed: list[Path] = []

    def claim() -> Path:  # once QTM and the robot answered: an unreachable lab writes nothing
        claimed.append(prepare_run_dir(scenario, args.out, overwrite=args.overwrite,
                                       command="twin lab"))
        return claimed[0]

    if refused_at_once(args.out, args.overwrite):  # bad input: refused before connecting
        claim()

    try:
        summary = execute_lab(scenario, config, claim, record=not args.no_record)
    except LabConnectError as error:
        print(f"twin lab: {error}", file=sys.stderr)
        return EXIT_INVALID
    out_dir = claimed[0]
    code = verdict(summary, not args.no_expect)
    if not args.quiet or code != EXIT_OK:
        stream = sys.stdout if code == EXIT_OK else sys.stderr
        print(format_summary(summary, out_dir, not args.no_expect), file=stream)
        print(format_lab(summary), file=stream)
    return code
