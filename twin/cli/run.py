"""``twin run``: one scenario, headless, into a run folder; exit status from its expectations."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from twin.cli import EXIT_FAILED, EXIT_OK
from twin.cli.common import add_scenario_arguments
from twin.recording.execute import execute
from twin.recording.run_folder import RECORDERS, prepare_run_dir
from twin.scenario import load_scenario
from twin.sim.compiled.glue import ENGINES
from twin.sim.engine import engine_choice


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run", help="run a scenario headless and write summary.json, trace.csv, run.rrd, run.mcap"
    )
    add_scenario_arguments(parser)
    parser.add_argument("--out", type=Path, help="run folder (default: logs/<name>-<UTC time>/)")
    add_overwrite_argument(parser)
    parser.add_argument("--no-expect", action="store_true", help="do not judge [expect]")
    parser.add_argument("--no-record", action="store_true", help="skip run.rrd and run.mcap")
    parser.add_argument("--plot", action="store_true", help="write PNG figures at the end")
    parser.add_argument("--recorder", choices=RECORDERS, default="process",
                        help="where the files are written: a child process on the other core "
                        "(default) or inline in the loop's process (for debugging)")
    parser.add_argument("--engine", choices=ENGINES, default="auto",
                        help="the closed loop in C (compiled: the BLF range-only law) or in "
                        "Python; both give the same numbers (default auto: compiled where it "
                        "applies)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.set_defaults(func=run)


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    """``--overwrite``: reuse a non-empty --out folder (its previous run's files are removed)."""
    parser.add_argument("--overwrite", action="store_true",
                        help="reuse a non-empty --out folder: remove the files a run writes "
                        "there (and only those) first; without it such a folder is refused")


def verdict(summary: dict[str, Any], judge_expectations: bool) -> int:
    """EXIT_FAILED for a run in error, a recording that failed to close (``sink_errors``: the
    recorder process reports a sink's failure when it ends) or a failed expectation."""
    if summary.get("status") != "ok" or summary.get("sink_errors"):
        return EXIT_FAILED
    if judge_expectations and not all(e.get("pass") for e in summary.get("expectations", ())):
        return EXIT_FAILED
    return EXIT_OK


def _fmt(value: Any, unit: str = "", digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def format_summary(summary: dict[str, Any], out_dir: Path, judge_expectations: bool) -> str:
    """The run's figures in five lines; a field the run never reached (a lab run that failed
    before its first frame) shows as n/a."""
    g = summary.get
    lines = [
        f"{g('scenario')} (seed {g('seed')}): {g('status')}"
        + (f" - {g('error')}" if g("error") else ""),
        f"  closest approach {_fmt(g('min_range_m'), ' m')}"
        f" (hull {_fmt(g('min_hull_range_m'), ' m')}), safe: {_fmt(g('safe'))}",
        f"  auxiliary-circle entries {_fmt(g('aux_entries'))},"
        f" converged at {_fmt(g('converged_at_s'), ' s', 1)}",
        f"  final range {_fmt(g('final_range_m'), ' m')},"
        f" bearing {_fmt(g('final_bearing_deg'), ' deg', 2)},"
        f" turn rate {_fmt(g('final_turn_rate_radps'), ' rad/s')}",
        f"  max wheel speed {_fmt(g('max_wheel_speed_mps'), ' m/s')},"
        f" saturated {_percent(g('saturated_fraction'))},"
        f" stale frames {_fmt(g('stale_frames'))}, watchdog stops {_fmt(g('watchdog_stops'))}",
    ]
    lines += [f"  recording failed: {error}" for error in g("sink_errors") or ()]
    if judge_expectations:
        for e in g("expectations") or ():
            mark = "pass" if e.get("pass") else "FAIL"
            lines.append(f"  [{mark}] {e.get('rule')} (value: {_fmt(e.get('value'))})")
    lines.append(f"  -> {out_dir}")
    return "\n".join(lines)


def _percent(fraction: Any) -> str:
    if isinstance(fraction, (int, float)) and not isinstance(fraction, bool):
        return _fmt(100 * float(fraction), " %", 1)
    return "n/a"


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    choice = engine_choice(scenario, args.engine)  # a refusal comes before the run folder exists
    if choice.stale:
        print(f"twin: note: running the Python loop: {choice.reason}", file=sys.stderr)
    out_dir = prepare_run_dir(scenario, args.out, overwrite=args.overwrite)
    summary = execute(scenario, out_dir, record=not args.no_record, plot=args.plot,
                      recorder=args.recorder, engine=args.engine)
    code = verdict(summary, not args.no_expect)
    if not args.quiet or code != EXIT_OK:
        stream = sys.stdout if code == EXIT_OK else sys.stderr
        print(format_summary(summary, out_dir, not args.no_expect), file=stream)
    return code
