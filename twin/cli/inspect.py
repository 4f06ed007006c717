"""``twin inspect RUN_DIR``: what a run recorded, read from its files (never from memory).

Prints the summary, the trace's extent, run.rrd's entities and run.mcap's channels with their row
and message counts and time spans, and the events; says when a recording is truncated (its
writer never closed it, e.g. after SIGKILL) and reads it up to its last flush anyway.

Exit status: 0 everything read and complete; 1 any damage (a recording truncated or corrupt, a
trace.csv cut short or malformed, a file missing, a summary.json that is not a summary, a folder
that is not a run: ``twin.recording.damage``), or the run ended in error; 2 no such folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twin.cli import EXIT_FAILED, EXIT_INVALID, EXIT_OK
from twin.recording.damage import find_damage, is_run_folder
from twin.recording.readback import (
    McapReport,
    RecordedEvent,
    RrdReport,
    RunReport,
    TraceReport,
    read_run,
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "inspect", help="print what a run folder recorded (summary, trace, run.rrd, run.mcap)"
    )
    parser.add_argument("run_dir", type=Path, help="run folder written by `twin run`")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--events", type=int, default=20, metavar="N",
                        help="list at most N events (default 20; 0 lists none)")
    parser.set_defaults(func=run)


def _s(t_ns: int | None) -> str:
    return "n/a" if t_ns is None else f"{t_ns * 1e-9:.3f} s"


def _mb(size: int) -> str:
    return f"{size / 1e6:.2f} MB"


def _state(truncated: bool) -> str:
    return ("TRUNCATED: no footer, the writer never closed it; read up to its last flush"
            if truncated else "complete")


def format_summary(summary: Mapping[str, Any] | None) -> list[str]:
    if summary is None:
        return ["summary.json: missing (the run did not finish)"]
    if not isinstance(summary, Mapping):
        return [f"summary.json: not a summary (a JSON {type(summary).__name__})"]
    lines = [f"summary.json: status {summary.get('status')}"
             + (f" - {summary['error']}" if summary.get("error") else "")
             + f" (scenario {summary.get('scenario')}, seed {summary.get('seed')})"]
    keys = ("duration_s", "ticks", "min_range_m", "aux_entries", "safe", "converged_at_s",
            "final_range_m", "final_bearing_deg", "final_turn_rate_radps")
    shown = [f"{k} = {summary[k]:.4g}" if isinstance(summary.get(k), float)
             else f"{k} = {summary.get(k)}" for k in keys if k in summary]
    if shown:
        lines.append("  " + ", ".join(shown))
    expectations = summary.get("expectations") or []
    failed = [e for e in expectations if not e.get("pass")]
    if expectations:
        lines.append(f"  expectations: {len(expectations) - len(failed)}/{len(expectations)} pass"
                     + "".join(f"\n    FAIL {e.get('rule')} (value {e.get('value')})"
                               for e in failed))
    return lines


def _trace_line(name: str, trace: TraceReport | None) -> str:
    if trace is None:
        return f"{name}: missing"
    extent = "" if trace.first_s is None else f", t = {trace.first_s:.3f} .. {trace.last_s:.3f} s"
    return f"{name}: {trace.rows} rows{extent}"


def format_fleet(report: RunReport) -> list[str]:
    """A fleet's summary table and files: each robot's trace.csv, fleet.csv."""
    summary = report.summary if isinstance(report.summary, Mapping) else {}
    fleet = summary.get("fleet") if isinstance(summary.get("fleet"), Mapping) else {}
    robots = summary.get("robots") if isinstance(summary.get("robots"), Mapping) else {}
    lines = []
    if fleet:
        keys = ("min_robot_distance_m", "closest_pair", "closest_time_s", "contact_distance_m",
                "touched", "contact_time_s")
        lines.append("  fleet: " + ", ".join(
            f"{k} = {fleet[k]:.4g}" if isinstance(fleet.get(k), float) else f"{k} = {fleet.get(k)}"
            for k in keys if k in fleet))
    for name, trace in report.robots.items():
        own = robots.get(name) if isinstance(robots.get(name), Mapping) else {}
        shown = ", ".join(f"{k} = {own[k]:.4g}" if isinstance(own.get(k), float)
                          else f"{k} = {own.get(k)}"
                          for k in ("status", "ticks", "min_range_m", "safe") if k in own)
        lines.append(_trace_line(f"robots/{name}/trace.csv", trace)
                     + (f"  (summary: {shown})" if shown else ""))
    lines.append(_trace_line("fleet.csv", report.fleet))
    return lines


def format_rrd(report: RrdReport) -> list[str]:
    span = report.span_ns
    temporal = {k: v for k, v in report.entities.items() if v.rows}
    lines = [
        f"run.rrd: {_mb(report.size_bytes)}, {_state(report.truncated)}"
        + (" (repaired a cut-off frame)" if report.repaired else ""),
        f"  sim_time {_s(span[0] if span else None)} .. {_s(span[1] if span else None)}; "
        f"{len(report.entities)} entities ({len(temporal)} with rows on sim_time); "
        f"blueprint {'stored' if report.has_blueprint else 'MISSING'}; "
        f"summary {'stored' if report.summary else 'absent'}",
    ]
    width = max((len(k) for k in temporal), default=0)
    for name, info in sorted(temporal.items()):
        lines.append(f"  {name:<{width}}  {info.rows:>7} rows  {info.chunks:>4} chunks  "
                     f"{_s(info.first_ns)} .. {_s(info.last_ns)}")
    return lines


def format_mcap(report: McapReport) -> list[str]:
    span = report.span_ns
    lines = [
        f"run.mcap: {_mb(report.size_bytes)}, {_state(report.truncated)}"
        + (f" ({report.error})" if report.error else ""),
        f"  log time {_s(span[0] if span else None)} .. {_s(span[1] if span else None)}; "
        f"{len(report.channels)} channels, {report.chunks} chunks; "
        f"schemas {', '.join(report.schemas)}; metadata {', '.join(report.metadata) or 'none'}",
    ]
    width = max((len(t) for t in report.channels), default=0)
    for topic, c in sorted(report.channels.items()):
        lines.append(f"  {topic:<{width}}  {c.schema:<24} {c.messages:>7} msgs  "
                     f"{_s(c.first_ns)} .. {_s(c.last_ns)}")
    return lines


def format_events(events: Sequence[RecordedEvent], source: str, limit: int) -> list[str]:
    lines = [f"events ({source}): {len(events)}"]
    for e in events[:max(limit, 0)]:
        lines.append(f"  {e.t_ns * 1e-9:9.3f} s  {e.level:<5}  {e.kind:<16} {e.message}")
    if len(events) > limit > 0:
        lines.append(f"  ... {len(events) - limit} more (--events N)")
    return lines


def format_report(report: RunReport, event_limit: int = 20) -> str:
    lines = [f"run folder: {report.run_dir}"]
    lines += format_summary(report.summary)
    if report.robots:
        lines += format_fleet(report)
    elif report.trace is not None:
        t = report.trace
        extent = "" if t.first_s is None else f", t = {t.first_s:.3f} .. {t.last_s:.3f} s"
        lines.append(f"trace.csv: {t.rows} rows{extent}")
    else:
        lines.append("trace.csv: missing")
    if report.rrd:
        lines += format_rrd(report.rrd)
    else:
        exists = (report.run_dir / "run.rrd").exists()
        lines.append("run.rrd: not read (corrupt: see damage)" if exists else "run.rrd: missing")
    lines += format_mcap(report.mcap) if report.mcap else ["run.mcap: missing"]
    source = report.mcap or report.rrd
    if source is not None:
        lines += format_events(source.events, "run.mcap" if report.mcap else "run.rrd",
                               event_limit)
        if report.mcap and report.rrd and len(report.mcap.events) != len(report.rrd.events):
            lines.append(f"  note: run.rrd holds {len(report.rrd.events)} events")
    lines += [f"problem: {p}" for p in report.problems]
    return "\n".join(lines)


def _usable(report: RunReport) -> RunReport:
    """The report with a summary.json that is not a JSON object set aside (damage names it)."""
    if report.summary is None or isinstance(report.summary, Mapping):
        return report
    return dataclasses.replace(report, summary=None)


def report_dict(report: RunReport) -> dict[str, Any]:
    def convert(value: Any) -> Any:
        if isinstance(value, Path):
            return str(value)
        if isinstance(value, Mapping):
            return {str(k): convert(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [convert(v) for v in value]
        return value

    out = convert(dataclasses.asdict(report))
    for name in ("rrd", "mcap"):
        part = getattr(report, name)
        if part is not None:
            out[name]["truncated"] = part.truncated
            out[name]["span_ns"] = part.span_ns
    return out


def verdict(report: RunReport, damage: Sequence[str] = ()) -> int:
    incomplete = any(r is not None and r.truncated for r in (report.rrd, report.mcap))
    failed = report.summary is not None and report.summary.get("status") != "ok"
    return EXIT_FAILED if incomplete or failed or report.problems or damage else EXIT_OK


def _read_undamaged(run_dir: Path, damage: Sequence[str]) -> RunReport:
    """``read_run``, but a run.rrd that ``damage`` calls corrupt is not read in this process
    (rerun's reader can abort the process on a damaged payload): the report then has no rrd."""
    rrd = run_dir / "run.rrd"
    if not any(d.startswith(f"{rrd}: corrupt") for d in damage):
        return read_run(run_dir)
    with tempfile.TemporaryDirectory() as tmp:
        view = Path(tmp)
        for entry in run_dir.iterdir():
            if entry.name != "run.rrd":
                (view / entry.name).symlink_to(entry.resolve())
        report = read_run(view)
    problems = tuple(p.replace(str(view), str(run_dir)) for p in report.problems)
    return dataclasses.replace(report, run_dir=run_dir, problems=problems)


def run(args: argparse.Namespace) -> int:
    if not args.run_dir.is_dir():
        print(f"twin: error: {args.run_dir}: not a run folder (no such directory)",
              file=sys.stderr)
        return EXIT_INVALID
    damage = find_damage(args.run_dir)
    if not is_run_folder(args.run_dir):
        if args.json:
            print(json.dumps({"run_dir": str(args.run_dir), "damage": damage}, indent=2))
        else:
            print("\n".join(f"damage: {d}" for d in damage))
        return EXIT_FAILED
    report = _usable(_read_undamaged(args.run_dir, damage))
    if args.json:
        print(json.dumps({**report_dict(report), "damage": damage}, indent=2, default=str))
    else:
        first, _, rest = format_report(report, args.events).partition("\n")
        print("\n".join([first, *(f"damage: {d}" for d in damage), rest]))
    return verdict(report, damage)
