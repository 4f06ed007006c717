"""A sweep's report: ``sweep.json`` (``counts.summarise``) and ``report.md`` with its figures.

Every rate stated (breach, entries into C_a, convergence) carries its count and a 95 % Wilson
interval (``sweep.intervals``): in sweep.json under ``rates`` and in each group, in report.md,
and as error bars in ``by_grid.png``. A breach rate is over finished runs (failed runs neither
breach nor keep r_s).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twin.sweeps.counts import (
    closest,
    entry_counts,
    exit_status,
    finding,
    format_m,
    reproduce_command,
    summarise,
)
from twin.sweeps.fleet_counts import fleet_markdown
from twin.sweeps.intervals import Rate, wilson
from twin.sweeps.model import RunSpec, SweepSpec, toml_value
from twin.sweeps.table import is_breach, is_failed, is_number

__all__ = ["breach_rate", "closest", "entry_counts", "exit_status", "finding", "markdown",
           "rates", "reproduce_command", "summarise", "write_json", "write_report"]

Row = Mapping[str, Any]
BREACH_ROWS_SHOWN = 50
"""report.md lists every certified breach and at most this many others (sweep.json has all)."""


def write_json(path: Path, summary: Mapping[str, Any]) -> Path:
    """sweep.json, written to a temporary file first (a reader never sees half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def breach_rate(rows: Sequence[Row]) -> Rate:
    """Breached runs of the finished ``rows`` (status ok), with its 95 % interval."""
    done = [r for r in rows if not is_failed(r)]
    return wilson(sum(is_breach(r) for r in done), len(done))


def convergence_rate(rows: Sequence[Row]) -> Rate:
    """Finished runs that converged onto C_d (``converged`` true), with its 95 % interval."""
    done = [r for r in rows if not is_failed(r) and r.get("converged") in (True, False)]
    return wilson(sum(r["converged"] is True for r in done), len(done))


def rates(rows: Sequence[Row], entries: Mapping[str, Any]) -> dict[str, Any]:
    """Every rate the report states, each ``Rate.as_dict`` (count, runs, rate, ci95)."""
    subsets = {
        "all": rows,
        "certified": [r for r in rows if r.get("certified") is True],
        "not certified": [r for r in rows if r.get("certified") is not True],
        "in Theta": [r for r in rows if r.get("in_theta") is True],
        "outside Theta": [r for r in rows if r.get("in_theta") is False],
    }
    out: dict[str, Any] = {
        "breach": {name: breach_rate(group).as_dict() for name, group in subsets.items()},
        "converged": convergence_rate(rows).as_dict(),
        "more_than_one_entry": {},
    }
    for regime in ("proven", "theorem6_only", "below_threshold"):
        side = entries[regime]
        out["more_than_one_entry"][regime] = wilson(side["more_than_once"], side["runs"]).as_dict()
    return out


def _rate_text(rate: Mapping[str, Any]) -> str:
    low, high = rate["ci95"]
    return Rate(rate["count"], rate["runs"], low, high).text()


def markdown(summary: Mapping[str, Any], figures: Sequence[str]) -> str:
    """report.md: the finding, a counts table, the figures, the breaches and the failures."""
    lines = [f"# Sweep `{summary['name']}`", "", f"**{summary['finding']}**", ""]
    breach = summary.get("rates", {}).get("breach", {})
    if breach:
        lines += [f"Breach rate of the finished certified runs: {_rate_text(breach['certified'])};"
                  f" of the others: {_rate_text(breach['not certified'])}.", ""]
    lines += [
        f"Base scenario `{summary['base']}`, sweep seed {summary['seed']}: {summary['samples']} "
        f"sample(s) x {summary['grid_points']} grid point(s) = {summary['planned_runs']} runs; "
        f"{summary['runs']} in the table.",
        "",
        "Rates are of finished runs, with 95 % Wilson score intervals.",
        "",
        "| group | runs | failed | breached r_s (rate, 95 % CI) | closest approach |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for group in summary["groups"]:
        rate = breach.get(group["group"])
        shown = _rate_text(rate) if rate else str(group["breached"])
        lines.append(
            f"| {group['group']} | {group['runs']} | {group['failed']} | {shown} "
            f"| {format_m(group['closest_approach_m'])} |"
        )
    if "rates" in summary:
        lines += ["", f"All finished runs: breached {_rate_text(breach['all'])}; converged "
                      f"onto C_d {_rate_text(summary['rates']['converged'])}."]
    if summary.get("fleet"):
        lines += ["", *fleet_markdown(summary["fleet"])]
    lines += ["", *_entries_text(summary["aux_entries"], summary.get("rates")), ""]
    lines += [f"![{Path(name).stem}]({name})" for name in figures]
    lines += ["", *_breach_section(summary), "", *_failure_section(summary), ""]
    execution = summary.get("execution") or {}
    if execution:
        shown = ", ".join(f"{k} {v}" for k, v in execution.items())
        lines += ["## Execution", "", shown, ""]
    return "\n".join(lines)


def _entries_text(entries: Mapping[str, Any], all_rates: Mapping[str, Any] | None) -> list[str]:
    def side(name: str, label: str) -> str:
        group = entries[name]
        most = "none" if group["max_entries"] is None else group["max_entries"]
        more = group["more_than_once"]
        if all_rates:
            more = _rate_text(all_rates["more_than_one_entry"][name])
        once = wilson(group["at_most_once"], group["runs"]).text()
        return f"| {label} | {group['runs']} | {once} | {more} | {most} |"

    return [
        "## Auxiliary-circle entries against the kappa threshold",
        "",
        f"{entries['rule']}. Runs started in Theta, by regime "
        f"({entries['threshold_undefined']} finished runs outside Theta have no threshold):",
        "",
        "| kappa regime | runs | at most one entry (rate, 95 % CI) | more than one (rate, 95 % "
        "CI) | most entries |",
        "| --- | ---: | ---: | ---: | ---: |",
        side("proven", "kappa >= k V delta^2 (proven)"),
        side("theorem6_only", "kappa_thr <= kappa < k V delta^2 (Theorem 6 only)"),
        side("below_threshold", "kappa < kappa_thr"),
        "",
        f"Runs contradicting Theorem 6 as printed: {len(entries['theorem6_contradictions'])}; "
        f"contradicting the proven bound: {len(entries['proven_contradictions'])}.",
    ]


def _breach_section(summary: Mapping[str, Any]) -> list[str]:
    breaches = summary["breaches"]
    lines = ["## Breaches of the safety circle", ""]
    if not breaches:
        return [*lines, "None."]
    shown = [b for b in breaches if b["certified"]]
    others = [b for b in breaches if not b["certified"]]
    shown += others[:BREACH_ROWS_SHOWN]
    lines += [
        "| run | certified | in Theta | r0 [m] | theta0 [deg] | closest [m] | reproduce |",
        "| ---: | --- | --- | ---: | ---: | ---: | --- |",
    ]
    lines += [_breach_line(b) for b in shown]
    if len(others) > BREACH_ROWS_SHOWN:
        lines += ["", f"{len(others) - BREACH_ROWS_SHOWN} more uncertified breaches in sweep.json."]
    return lines


def _breach_line(b: Mapping[str, Any]) -> str:
    theta = b["initial_bearing_rad"]
    theta_deg = f"{theta * 180 / 3.141592653589793:.1f}" if is_number(theta) else "n/a"
    r0 = f"{b['initial_range_m']:.3f}" if is_number(b["initial_range_m"]) else "n/a"
    return (
        f"| {b['run']} | {b['certified']} | {b['in_theta']} | {r0} | {theta_deg} "
        f"| {b['min_range_m']:.4f} | `{b['command']}` |"
    )


def _failure_section(summary: Mapping[str, Any]) -> list[str]:
    failures = summary["failures"]
    lines = ["## Failed runs", ""]
    if not failures:
        return [*lines, "None."]
    lines += ["| run | error | reproduce |", "| ---: | --- | --- |"]
    for f in failures:
        error = str(f["error"] or "").replace("|", "\\|")
        lines.append(f"| {f['run']} | {error} | `{f['command']}` |")
    return lines


def _clean(value: Any) -> Any:
    """NaN and infinities -> None, recursively (sweep.json is strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def grid_panels(spec: SweepSpec, runs: Sequence[RunSpec], rows: Sequence[Row]) -> list[Any]:
    """One plane panel per grid point, with the circles, delta and direction of that point."""
    from twin.scenario import load_scenario
    from twin.sweeps.plots import Panel

    count = spec.grid_points
    panels = []
    for g, run in enumerate(runs[:count]):
        scenario = load_scenario(spec.base, run.override_map())
        title = ", ".join(f"{k} = {toml_value(v)}" for k, v in run.swept[: len(spec.grid)])
        mine = [r for r in rows if r["run"] % count == g]
        panels.append(Panel(title or spec.name, mine, scenario.circles,
                            scenario.controller.delta, scenario.controller.direction))
    return panels


def sweep_circles(spec: SweepSpec, runs: Sequence[RunSpec]) -> tuple[float | None, float | None]:
    """(r_s, r_a) [m] shared by every grid point, None for one the sweep varies."""
    from twin.scenario import load_scenario

    circles = {load_scenario(spec.base, r.override_map()).circles for r in runs[: spec.grid_points]}
    swept = set(spec.swept_keys)
    if "circles.safety_m" in swept or len({c.safety_m for c in circles}) > 1:
        r_s = None
    else:
        r_s = next(iter(circles)).safety_m
    r_a_values = {c.auxiliary_m for c in circles}
    r_a = None if "circles.auxiliary_m" in swept or len(r_a_values) > 1 else r_a_values.pop()
    return r_s, r_a


def write_report(
    out_dir: Path,
    spec: SweepSpec,
    runs: Sequence[RunSpec],
    rows: Sequence[Row],
    execution: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write sweep.json, report.md and the PNGs into ``out_dir``; return the summary."""
    from twin.sweeps import plots

    r_s, r_a = sweep_circles(spec, runs)
    summary = dict(summarise(spec, runs, rows, safety_m=r_s, execution=execution))
    summary["rates"] = rates(rows, summary["aux_entries"])
    summary = _clean(summary)
    write_json(out_dir / "sweep.json", summary)
    panels = grid_panels(spec, runs, rows)
    ref_s = r_s if r_s is not None else min(p.circles.safety_m for p in panels)
    figures = [
        plots.plot_plane(out_dir / "plane.png", panels, ref_s),
        plots.plot_closest(out_dir / "closest_approach.png", rows, ref_s, r_a or math.nan),
        plots.plot_entries(out_dir / "aux_entries.png", rows),
    ]
    if spec.grid:
        keys = [k for k, _ in spec.grid]
        figures.append(plots.plot_by_grid(out_dir / "by_grid.png", rows, keys, ref_s))
    text = markdown(summary, [f.name for f in figures])
    (out_dir / "report.md").write_text(text, encoding="utf-8")
    return summary
