"""``twin calibrate LAB_RUN... --params K,K --out FIT.toml [--validate LAB_RUN...]``: fit
scenario keys to lab runs, then replay runs the fit did not see."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twin.cli import EXIT_OK
from twin.cli.common import add_override_arguments
from twin.errors import ScenarioError
from twin.fit.calibrate import FITTABLE, calibrate, held_out_errors, parse_params
from twin.fit.fit_file import fit_outputs, format_fit, format_validation, write_fit
from twin.fit.lab_run import (
    FRAMES_CSV,
    SCENARIO_TOML,
    TICKS_CSV,
    WHEELS_CSV,
    LabRun,
    lab_scenario,
    load_lab_run,
    split_run,
)
from twin.scenario import scenario_to_dict

MAX_HORIZON_S = 60.0
DEFAULT_HOLD_OUT = 0.3
"""Fraction of a single run (the last part of its time) held out when no --validate is given."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate", help="fit scenario keys (latencies, [robot_model]) to lab runs",
        description="A global search over the latencies (cost profiles over a grid), then "
        "least squares on the H-second prediction errors of `twin replay` over every given "
        "run from its best cell (and from any second minimum). Writes FIT.toml (the "
        "identifiable keys in their sections; every command that takes a scenario accepts it "
        "as --overrides FIT.toml), FIT.json (standard errors, correlations, residuals, the "
        "profiles, the validation) and FIT.png (the profiles). The fit is judged on runs it "
        "did not see: --validate runs, else the last part of a single run (--hold-out). "
        f"Fittable: {', '.join(FITTABLE)}.",
    )
    parser.add_argument("lab_runs", type=Path, nargs="+", metavar="LAB_RUN",
                        help="twin lab run folders to fit")
    parser.add_argument("--params", required=True, metavar="KEY,KEY,...",
                        help="the keys to fit, e.g. link.latency_s,robot_model.wheel_radius_m")
    parser.add_argument("--out", type=Path, required=True, metavar="FIT.toml",
                        help="the fit file to write (FIT.json and FIT.png go beside it)")
    parser.add_argument("--validate", type=Path, nargs="+", default=[], metavar="LAB_RUN",
                        help="lab runs the fit does not see: their replay errors before and "
                        "after the fit are reported")
    parser.add_argument("--hold-out", type=float, default=None, metavar="FRACTION",
                        help="fraction of each fitted run (its last part) held out for the "
                        f"validation; default {DEFAULT_HOLD_OUT:g} for a single run without "
                        "--validate, else 0")
    parser.add_argument("--horizon-s", type=float, default=1.0,
                        help="restart interval of the replay the fit minimises [s] (default 1: "
                        "more segments, and a stalled link costs less of the run)")
    add_override_arguments(parser)
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the FIT.toml / .json / .png of an earlier calibration")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.set_defaults(func=run)


def _hold_out(args: argparse.Namespace) -> float:
    value = args.hold_out
    if value is None:
        return DEFAULT_HOLD_OUT if len(args.lab_runs) == 1 and not args.validate else 0.0
    if not 0.0 <= value <= 0.5:
        raise ScenarioError("--hold-out", value, "must be in [0, 0.5] (a fraction of the run)")
    return float(value)


def check_outputs(out: Path, overwrite: bool, inputs: list[Path]) -> list[Path]:
    """Every file the command writes, checked before any work: none may be an input (a lab
    run's logs or scenario copy: refused even with --overwrite), none may exist unless
    --overwrite."""
    if out.suffix != ".toml":
        raise ScenarioError("--out", str(out), "must name a .toml file")
    outputs = fit_outputs(out)
    read = {p.resolve() for p in inputs}
    for path in outputs:
        if path.resolve() in read or any(path.exists() and p.exists() and path.samefile(p)
                                         for p in inputs):
            raise ScenarioError("--out", str(out), f"would write {path}, an input of this "
                                "command (a lab run's own file): choose another --out")
        if path.is_dir():
            raise ScenarioError("--out", str(out), f"{path} is a folder")
        if path.exists() and not overwrite:
            raise ScenarioError("--out", str(out), f"{path} exists; give --overwrite or "
                                "another name")
    return outputs


def _refuse_duplicates(runs: list[LabRun]) -> None:
    """The same run twice (by the content of its logs, not its path) would count twice."""
    seen: dict[str, Path] = {}
    for run in runs:
        if run.digest in seen:
            raise ScenarioError("LAB_RUN", str(run.path), f"the same run as {seen[run.digest]} "
                                "(identical ticks.csv, wheels.csv, frames.csv): a run given "
                                "twice would count twice and shrink the standard errors")
        seen[run.digest] = run.path


def run(args: argparse.Namespace) -> int:
    keys = parse_params(args.params)
    if not 0 < args.horizon_s <= MAX_HORIZON_S:
        raise ScenarioError("--horizon-s", args.horizon_s, f"must be in (0, {MAX_HORIZON_S:g}] s")
    hold_out = _hold_out(args)
    folders = [*args.lab_runs, *args.validate]
    inputs = [f / name for f in folders
              for name in (SCENARIO_TOML, TICKS_CSV, WHEELS_CSV, FRAMES_CSV)]
    inputs += getattr(args, "override_files", [])  # --overrides FILE is an input too
    check_outputs(args.out, args.overwrite, inputs)
    loaded = [load_lab_run(path) for path in args.lab_runs]
    validation = [load_lab_run(path) for path in args.validate]
    _refuse_duplicates([*loaded, *validation])
    runs, held = loaded, validation
    if hold_out > 0:
        parts = [split_run(r, hold_out) for r in loaded]
        runs, held = [p[0] for p in parts], [*validation, *(p[1] for p in parts)]
    raws = [scenario_to_dict(lab_scenario(r, args.overrides)) for r in runs]
    result = calibrate(runs, raws, keys, args.horizon_s)
    held_raws = [scenario_to_dict(lab_scenario(r, args.overrides)) for r in held]
    checked = held_out_errors(held, held_raws, result) if held else None
    if checked is not None:
        checked["hold_out"] = hold_out
    report = write_fit(args.out, result, [str(r.path) for r in loaded], checked)
    if not args.quiet:
        if hold_out > 0:
            print(f"twin calibrate: the last {hold_out:.0%} of each run is held out for the "
                  "validation (--hold-out 0 to fit it all)")
        print(format_fit(result))
        if checked is not None:
            print(format_validation(checked))
        print(f"  -> {args.out} (report {report}, profiles {report.with_suffix('.png')})")
    if result.misfit:
        print(f"twin: warning: {result.misfit}", file=sys.stderr)
    return EXIT_OK
