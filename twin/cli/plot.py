"""``twin plot RUN_DIR``: PNG figures of a run in the paper's style, written into its folder.

trajectory.png (the path with H and the circles C_d, C_a, C_s), range_bearing_control.png (the
paper's three panels against time) and diagnostics.png (wheels, eta, barrier margin, range
rate), all from the folder's trace.csv, scenario.toml and summary.json. A fleet's folder
(docs/fleet.md) gets fleet_trajectory.png (every robot's path) and fleet_range_distance.png (range
per robot, the least robot distance), from robots/<name>/trace.csv and fleet.csv
(``plots_fleet``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twin.cli import COMMAND_HELP, EXIT_INVALID, EXIT_OK


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("plot", help=COMMAND_HELP["plot"])
    parser.add_argument("run_dir", type=Path, help="run folder written by `twin run`")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not args.run_dir.is_dir():
        print(f"twin: error: {args.run_dir}: not a run folder (no such directory)",
              file=sys.stderr)
        return EXIT_INVALID
    from twin.recording.damage import find_damage
    from twin.recording.plots import plot_run

    damage = [d for d in find_damage(args.run_dir) if "run.rrd" not in d and "run.mcap" not in d]
    if damage:  # the figures come from trace.csv, scenario.toml and summary.json
        more = f" (and {len(damage) - 1} more: twin inspect)" if len(damage) > 1 else ""
        print(f"twin: error: cannot plot: {damage[0]}{more}", file=sys.stderr)
        return EXIT_INVALID
    for path in plot_run(args.run_dir):  # RecordingError -> exit 1 in cli.main (fleet: plots_fleet)
        print(path)
    return EXIT_OK
