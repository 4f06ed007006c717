"""``twin run``: one scenario, headless, into a run folder; exit status from its expectations."""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import tomli_w

from khepera_twin.cli import EXIT_FAILED, EXIT_OK
from khepera_twin.cli.common import add_scenario_arguments
from khepera_twin.compiled_loop import ENGINES
from khepera_twin.loop import RunInterrupted, choose_engine, run_scenario
from khepera_twin.paths import LOGS_DIR
from khepera_twin.recording.csv_sink import CsvSink
from khepera_twin.recording.recorder_process import RecorderProcess, SinkSpec
from khepera_twin.scenario import Scenario, load_scenario, scenario_to_dict
from khepera_twin.trace import TraceSink


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run", help="run a scenario headless and write summary.json, trace.csv, run.rrd, run.mcap"
    )
    add_scenario_arguments(parser)
    parser.add_argument("--out", type=Path, help="run folder (default: logs/<name>-<UTC time>/)")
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


def default_run_dir(name: str, root: Path = LOGS_DIR) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    candidate = root / f"{name}-{stamp}"
    suffix = 1
    while candidate.exists():
        suffix += 1
        candidate = root / f"{name}-{stamp}-{suffix}"
    return candidate


RECORDERS = ("process", "inline")


def recording_sinks(out_dir: Path, *, background: bool = False) -> list[TraceSink]:
    """run.rrd and run.mcap sinks.

    background: write on worker threads. Right for a real-time loop that sleeps between ticks;
        wrong for an offline run, where a writer thread holding the GIL makes the loop wait for
        it after every ``mj_step`` (measured: 1.34 s against 1.15 s for the 150 s paper run).
    """
    from khepera_twin.recording.mcap_sink import McapSink
    from khepera_twin.recording.rerun_sink import RerunSink

    return [
        RerunSink(out_dir / "run.rrd", background=background),
        McapSink(out_dir / "run.mcap", background=background),
    ]


def run_sinks(out_dir: Path, record: bool, recorder: str = "process") -> list[TraceSink]:
    """The sinks of ``twin run``: trace.csv, and run.rrd and run.mcap when ``record``.

    recorder: ``"process"`` puts them all behind one ``RecorderProcess`` (a child process
        writes the files, the loop pays one pickle per block); ``"inline"`` writes them in the
        loop's thread, as the lab does with threads (``recording_sinks``).
    """
    if recorder == "process":
        specs = [SinkSpec("csv", out_dir / "trace.csv")]
        if record:
            specs += [SinkSpec("rerun", out_dir / "run.rrd"),
                      SinkSpec("mcap", out_dir / "run.mcap")]
        return [RecorderProcess(specs)]
    if recorder != "inline":
        raise ValueError(f"recorder = {recorder!r}: must be one of {', '.join(RECORDERS)}")
    sinks: list[TraceSink] = [CsvSink(out_dir / "trace.csv")]
    if record:
        sinks.extend(recording_sinks(out_dir))
    return sinks


def prepare_run_dir(scenario: Scenario, out: Path | None) -> Path:
    """Create the run folder and write the resolved scenario into it before anything runs."""
    out_dir = out if out is not None else default_run_dir(scenario.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "scenario.toml").write_text(tomli_w.dumps(scenario_to_dict(scenario)))
    return out_dir


def write_summary(out_dir: Path, summary: dict[str, Any]) -> Path:
    path = out_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    return path


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")


def verdict(summary: dict[str, Any], judge_expectations: bool) -> int:
    """EXIT_FAILED for a run in error, a recording that failed to close (``sink_errors``: the
    recorder process reports a sink's failure when it ends) or a failed expectation."""
    if summary["status"] != "ok" or summary.get("sink_errors"):
        return EXIT_FAILED
    if judge_expectations and not all(e["pass"] for e in summary["expectations"]):
        return EXIT_FAILED
    return EXIT_OK


def _fmt(value: Any, unit: str = "", digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}{unit}"
    return f"{value}{unit}"


def format_summary(summary: dict[str, Any], out_dir: Path, judge_expectations: bool) -> str:
    lines = [
        f"{summary['scenario']} (seed {summary['seed']}): {summary['status']}"
        + (f" - {summary['error']}" if summary["error"] else ""),
        f"  closest approach {_fmt(summary['min_range_m'], ' m')}"
        f" (hull {_fmt(summary['min_hull_range_m'], ' m')}), safe: {summary['safe']}",
        f"  auxiliary-circle entries {summary['aux_entries']},"
        f" converged at {_fmt(summary['converged_at_s'], ' s', 1)}",
        f"  final range {_fmt(summary['final_range_m'], ' m')},"
        f" bearing {_fmt(summary['final_bearing_deg'], ' deg', 2)},"
        f" turn rate {_fmt(summary['final_turn_rate_radps'], ' rad/s')}",
        f"  max wheel speed {_fmt(summary['max_wheel_speed_mps'], ' m/s')},"
        f" saturated {_fmt(100 * summary['saturated_fraction'], ' %', 1)},"
        f" stale frames {summary['stale_frames']}, watchdog stops {summary['watchdog_stops']}",
    ]
    lines += [f"  recording failed: {error}" for error in summary.get("sink_errors", ())]
    if judge_expectations:
        for e in summary["expectations"]:
            mark = "pass" if e["pass"] else "FAIL"
            lines.append(f"  [{mark}] {e['rule']} (value: {_fmt(e['value'])})")
    lines.append(f"  -> {out_dir}")
    return "\n".join(lines)


def execute(
    scenario: Scenario,
    out_dir: Path,
    record: bool,
    plot: bool = False,
    recorder: str = "inline",
    engine: str = "auto",
) -> dict[str, Any]:
    """Run a scenario into ``out_dir``: trace.csv (+ run.rrd, run.mcap), summary.json (+ PNGs).

    recorder: see ``run_sinks``. ``twin run`` passes ``"process"``; the default stays
        ``"inline"`` for callers that already keep every core busy (a sweep's workers), where
        a recorder process per run would only add its start-up and imports (about 0.7 s of CPU).
    engine: see ``run_scenario``.
    """
    try:
        result = run_scenario(scenario, run_sinks(out_dir, record, recorder), engine)
    except RunInterrupted as interrupted:
        write_summary(out_dir, interrupted.result.summary)
        raise
    write_summary(out_dir, result.summary)
    if plot:
        from khepera_twin.recording.plots import plot_run

        plot_run(out_dir)
    return result.summary


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    choose_engine(scenario, args.engine)  # a refused engine fails before the run folder exists
    out_dir = prepare_run_dir(scenario, args.out)
    summary = execute(scenario, out_dir, record=not args.no_record, plot=args.plot,
                      recorder=args.recorder, engine=args.engine)
    code = verdict(summary, not args.no_expect)
    if not args.quiet or code != EXIT_OK:
        stream = sys.stdout if code == EXIT_OK else sys.stderr
        print(format_summary(summary, out_dir, not args.no_expect), file=stream)
    return code
