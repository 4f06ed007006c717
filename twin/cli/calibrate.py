"""``twin calibrate LAB_RUN... --params K,K --out FIT.toml``: fit scenario keys to lab runs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twin.cli import EXIT_OK
from twin.cli.common import add_override_arguments
from twin.errors import ScenarioError
from twin.fit.calibrate import FITTABLE, calibrate, parse_params
from twin.fit.fit_file import format_fit, write_fit
from twin.fit.lab_run import lab_scenario, load_lab_run
from twin.scenario import scenario_to_dict

MAX_HORIZON_S = 60.0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate", help="fit scenario keys (latencies, [robot_model]) to lab runs",
        description="Least squares on the H-second prediction errors of `twin replay` over "
        "every given run. Writes FIT.toml (the identifiable keys in their sections; every "
        "command that takes a scenario accepts it as --overrides FIT.toml) and FIT.json "
        f"(standard errors, correlations, residuals). Fittable: {', '.join(FITTABLE)}.",
    )
    parser.add_argument("lab_runs", type=Path, nargs="+", metavar="LAB_RUN",
                        help="twin lab run folders")
    parser.add_argument("--params", required=True, metavar="KEY,KEY,...",
                        help="the keys to fit, e.g. link.latency_s,robot_model.wheel_radius_m")
    parser.add_argument("--out", type=Path, required=True, metavar="FIT.toml",
                        help="the fit file to write (its report goes beside it, .json)")
    parser.add_argument("--horizon-s", type=float, default=1.0,
                        help="restart interval of the replay the fit minimises [s] (default 1: "
                        "more segments, and a stalled link costs less of the run)")
    add_override_arguments(parser)
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    keys = parse_params(args.params)
    if not 0 < args.horizon_s <= MAX_HORIZON_S:
        raise ScenarioError("--horizon-s", args.horizon_s, f"must be in (0, {MAX_HORIZON_S:g}] s")
    if args.out.suffix != ".toml":
        raise ScenarioError("--out", str(args.out), "must name a .toml file")
    if args.out.exists() and not args.overwrite:
        raise ScenarioError("--out", str(args.out), "exists; give --overwrite or another name")
    runs = [load_lab_run(path) for path in args.lab_runs]
    raws = [scenario_to_dict(lab_scenario(r, args.overrides)) for r in runs]
    result = calibrate(runs, raws, keys, args.horizon_s)
    report = write_fit(args.out, result, [str(r.path) for r in runs])
    if not args.quiet:
        print(format_fit(result))
        print(f"  -> {args.out} (report {report})")
    if result.misfit:
        print(f"twin: warning: {result.misfit}", file=sys.stderr)
    return EXIT_OK
