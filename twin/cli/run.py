"""``twin run``: one scenario, headless, into a run folder; exit status from its expectations."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from twin.cli import EXIT_FAILED, EXIT_OK
from twin.cli.common import add_scenario_arguments
from twin.errors import ScenarioError
from twin.recording.execute import execute
from twin.recording.run_folder import RECORDERS, prepare_run_dir
from twin.scenario import load_scenario
from twin.scenario.ideal import replaced_note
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


SWEEP_KEYS = ("base", "grid", "random", "runs")
"""Top-level keys only a sweep file has (docs/sweeps.md); a scenario has none of them."""


def refuse_wrong_file(path: Path, want: str) -> None:
    """Raise ``ScenarioError`` naming the right command when ``path`` is a sweep file and a
    scenario is wanted (``want="scenario"``), or the other way round (``want="sweep"``);
    a file that cannot be read is left to the loader, which says why."""
    import tomllib

    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    sweep_keys = [k for k in SWEEP_KEYS if k in data]
    is_sweep = "base" in data and len(sweep_keys) >= 2
    if want == "scenario" and is_sweep:
        raise ScenarioError("file", str(path), f"is a sweep file (it has {', '.join(sweep_keys)})"
                            f", not a scenario: run it with `twin sweep {path}`")
    if want == "sweep" and not is_sweep and ("robot" in data or "controller" in data):
        raise ScenarioError("file", str(path), "is a scenario, not a sweep file (it has no "
                            f"base, grid or random): run it with `twin run {path}`, or sweep "
                            "it from a sweep file whose base names it (docs/sweeps.md)")


def _fmt(value: Any, unit: str = "", digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def format_summary(summary: dict[str, Any], out_dir: Path, judge_expectations: bool) -> str:
    """The run's figures in five lines; a field the run never reached (a lab run that failed
    before its first frame) shows as n/a. A fleet: the robots' closest approach to each other,
    then each robot's figures."""
    if "fleet" in summary:
        return _format_fleet(summary, out_dir, judge_expectations)
    g = summary.get
    status = "ran to the end" if g("status") == "ok" else f"run status {g('status')}"
    lines = [
        f"{g('scenario')} (seed {g('seed')}): {status}"
        + (f" - {g('error')}" if g("error") else ""),
        f"  closest approach {_fmt(g('min_range_m'), ' m')} of the centre to H"
        f" ({_fmt(g('min_hull_range_m'), ' m')} of the body's rim), {_safety(g('safe'))}",
        f"  auxiliary-circle entries {_fmt(g('aux_entries'))}, {_converged(summary)}",
        f"  final range {_fmt(g('final_range_m'), ' m')},"
        f" bearing {_fmt(g('final_bearing_deg'), ' deg', 2)},"
        f" turn rate {_fmt(g('final_turn_rate_radps'), ' rad/s')}",
        f"  max wheel speed {_fmt(g('max_wheel_speed_mps'), ' m/s')},"
        f" saturated {_percent(g('saturated_fraction'))},"
        f" stale frames {_fmt(g('stale_frames'))}, watchdog stops {_fmt(g('watchdog_stops'))}",
    ]
    return "\n".join([*lines, *_closing_lines(summary, out_dir, judge_expectations)])


def _closing_lines(summary: dict[str, Any], out_dir: Path, judge_expectations: bool
                   ) -> list[str]:
    """A recording that failed, each expectation judged (when judged), and the run folder."""
    lines = [f"  recording failed: {error}" for error in summary.get("sink_errors") or ()]
    if judge_expectations:
        for e in summary.get("expectations") or ():
            mark = "pass" if e.get("pass") else "FAIL"
            lines.append(f"  [{mark}] {e.get('rule')} (value: {_fmt(e.get('value'))})")
    return [*lines, f"  -> {out_dir}"]


def _format_fleet(summary: dict[str, Any], out_dir: Path, judge_expectations: bool) -> str:
    g, f = summary.get, summary["fleet"]
    status = "ran to the end" if g("status") == "ok" else f"run status {g('status')}"
    pair = "-".join(f.get("closest_pair") or ()) or "n/a"
    touched = (f"TOUCHED (centres within {_fmt(f.get('contact_distance_m'), ' m', 3)}) first at "
               f"{_fmt(f.get('contact_time_s'), ' s', 2)}") if f.get("touched") else "never touched"
    lines = [
        f"{g('scenario')} (seed {g('seed')}, {g('robot_count')} robots): {status}"
        + (f" - {g('error')}" if g("error") else ""),
        f"  robots' closest centre distance {_fmt(f.get('min_robot_distance_m'), ' m')}"
        f" ({pair} at {_fmt(f.get('closest_time_s'), ' s', 2)}), {touched}",
    ]
    for name, s in (g("robots") or {}).items():
        lines.append(f"  {name}: closest approach {_fmt(s.get('min_range_m'), ' m')} to H, "
                     f"{_safety(s.get('safe'))}, aux entries {_fmt(s.get('aux_entries'))}, "
                     f"final range {_fmt(s.get('final_range_m'), ' m')}, {_converged(s)}")
    return "\n".join([*lines, *_closing_lines(summary, out_dir, judge_expectations)])


def _safety(safe: Any) -> str:
    """``kept r >= r_s`` / ``BREACHED r_s`` / ``safety n/a`` (a run that never started)."""
    if safe is True:
        return "safe: kept r >= r_s"
    if safe is False:
        return "NOT SAFE: breached r_s"
    return "safe: n/a"


def _converged(summary: dict[str, Any]) -> str:
    """``converged at 42.1 s`` or ``did not converge within the run``."""
    at = summary.get("converged_at_s")
    if isinstance(at, (int, float)) and not isinstance(at, bool) and math.isfinite(at):
        return f"converged at {at:.1f} s"
    if summary.get("status") == "ok":
        return "did not converge onto C_d within the run"
    return "convergence n/a"


def _percent(fraction: Any) -> str:
    if isinstance(fraction, (int, float)) and not isinstance(fraction, bool):
        return _fmt(100 * float(fraction), " %", 1)
    return "n/a"


def run(args: argparse.Namespace) -> int:
    refuse_wrong_file(args.scenario, "scenario")
    scenario = load_scenario(args.scenario, args.overrides)
    choice = engine_choice(scenario, args.engine)  # a refusal comes before the run folder exists
    note = replaced_note(scenario)
    if note:
        print(note, file=sys.stderr)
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
