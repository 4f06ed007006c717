"""What a sweep found: ``sweep.json`` (counts from the table) and ``report.md`` with its figures.

Definitions (every count is over the rows of ``results.csv``):

- failed: status is not ``ok`` (the run raised, or reported an error such as divergence);
- breached: status ``ok`` and ``safe`` false (closest approach ``min_range_m`` < r_s);
- certified / in Theta: the row's ``certified`` / ``in_theta`` flags;
- entries against the threshold: Theorem 6 as printed predicts at most one entry into C_a when
  ``kappa_ratio`` = kappa / (k V delta^2 exp(-2 W(0))) >= 1; the proof supports it only for
  kappa >= k V delta^2 (``single_entry_proven``), see ``control.certificate``.
"""

from __future__ import annotations

import json
import math
import os
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twin.sweep.spec import RunSpec, SweepSpec, toml_value
from twin.sweep.table import is_breach, is_failed, is_number

Row = Mapping[str, Any]
BREACH_ROWS_SHOWN = 50
"""report.md lists every certified breach and at most this many others (sweep.json has all)."""


# ----------------------------------------------------------------------------- counting


def closest(rows: Sequence[Row]) -> float | None:
    """Smallest ``min_range_m`` over finished rows [m] (None when there is none)."""
    done = [r for r in rows if not is_failed(r)]
    values = [r["min_range_m"] for r in done if is_number(r.get("min_range_m"))]
    return min(values) if values else None


def _group(rows: Sequence[Row], name: str) -> dict[str, Any]:
    done = [r for r in rows if not is_failed(r) and is_number(r.get("min_range_m"))]
    worst = min(done, key=lambda r: r["min_range_m"], default=None)
    return {
        "group": name,
        "runs": len(rows),
        "failed": len(rows) - len(done),
        "breached": sum(is_breach(r) for r in rows),
        "closest_approach_m": closest(done),
        "closest_run": worst["run"] if worst is not None else None,
    }


def entry_counts(rows: Sequence[Row]) -> dict[str, Any]:
    """Entries into C_a by kappa regime, over finished runs whose threshold is defined (in Theta).

    Regimes: ``proven`` kappa >= k V delta^2 (at most one entry, as the proof supports);
    ``theorem6_only`` kappa_thr <= kappa < k V delta^2 (Theorem 6 as printed claims at most one
    entry; the certificate shows it can fail); ``below`` kappa < kappa_thr (several allowed).
    """
    done = [r for r in rows if not is_failed(r) and isinstance(r.get("aux_entries"), int)]
    defined = [r for r in done if is_number(r.get("kappa_ratio"))]
    above = [r for r in defined if r["kappa_ratio"] >= 1.0]
    proven = [r for r in above if r.get("single_entry_proven") is True]
    theorem6_only = [r for r in above if r.get("single_entry_proven") is not True]
    below = [r for r in defined if r["kappa_ratio"] < 1.0]

    def side(group: Sequence[Row]) -> dict[str, Any]:
        entries = [r["aux_entries"] for r in group]
        return {
            "runs": len(group),
            "at_most_once": sum(e <= 1 for e in entries),
            "more_than_once": sum(e > 1 for e in entries),
            "max_entries": max(entries, default=None),
        }

    return {
        "rule": "kappa >= kappa_thr = k V delta^2 exp(-2 W(0)): at most one entry into C_a by "
        "Theorem 6 as printed; kappa >= k V delta^2: at most one entry as the proof supports",
        "proven": side(proven),
        "theorem6_only": side(theorem6_only),
        "below_threshold": side(below),
        "threshold_undefined": len(done) - len(defined),
        "theorem6_contradictions": [r["run"] for r in above if r["aux_entries"] > 1],
        "proven_contradictions": [r["run"] for r in proven if r["aux_entries"] > 1],
    }


def summarise(
    spec: SweepSpec,
    runs: Sequence[RunSpec],
    rows: Sequence[Row],
    *,
    safety_m: float | None,
    execution: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``sweep.json`` dict: counts, closest approaches, entries, breaches, failures.

    safety_m: r_s of the sweep [m] (None when the sweep varies it).
    """
    by_index = {run.index: run for run in runs}
    certified = [r for r in rows if r.get("certified") is True]
    uncertified = [r for r in rows if r.get("certified") is not True]
    in_theta = [r for r in rows if r.get("in_theta") is True]
    outside = [r for r in rows if r.get("in_theta") is not True]
    breaches = sorted((r for r in rows if is_breach(r)), key=lambda r: r["min_range_m"])
    failures = [r for r in rows if is_failed(r)]
    summary: dict[str, Any] = {
        "sweep": str(spec.path),
        "name": spec.name,
        "base": str(spec.base),
        "seed": spec.seed,
        "samples": spec.samples,
        "grid_points": spec.grid_points,
        "planned_runs": len(runs),
        "runs": len(rows),
        "complete": len(rows) == len(runs),
        "ok": len(rows) - len(failures),
        "failed_runs": len(failures),
        "certified": len(certified),
        "uncertified": len(uncertified),
        "in_theta": len(in_theta),
        "outside_theta": len(outside),
        "violations_certified": sum(is_breach(r) for r in certified),
        "violations_uncertified": sum(is_breach(r) for r in uncertified),
        "safety_m": safety_m,
        "worst_closest_approach_m": closest(rows),
        "worst_closest_approach_certified_m": closest(certified),
        "worst_closest_approach_uncertified_m": closest(uncertified),
        "worst_closest_approach_in_theta_m": closest(in_theta),
        "worst_closest_approach_outside_theta_m": closest(outside),
        "groups": [
            _group(certified, "certified"),
            _group(uncertified, "not certified"),
            _group(in_theta, "in Theta"),
            _group(outside, "outside Theta"),
        ],
        "aux_entries": entry_counts(rows),
        "breaches": [_listing(spec, r, by_index) for r in breaches],
        "failures": [{**_listing(spec, r, by_index), "error": r.get("error")} for r in failures],
        "execution": dict(execution or {}),
    }
    summary["finding"] = finding(summary)
    return summary


def _listing(spec: SweepSpec, row: Row, by_index: Mapping[int, RunSpec]) -> dict[str, Any]:
    run = by_index.get(row["run"])
    return {
        "run": row["run"],
        "seed": row["seed"],
        "certified": row.get("certified"),
        "in_theta": row.get("in_theta"),
        "initial_range_m": row.get("initial_range_m"),
        "initial_bearing_rad": row.get("initial_bearing_rad"),
        "min_range_m": row.get("min_range_m"),
        "swept": {k: row.get(k) for k in spec.swept_keys},
        "command": reproduce_command(spec, run) if run is not None else None,
    }


def _m(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f} m"


def finding(summary: Mapping[str, Any]) -> str:
    """One sentence: certified breaches, closest approach, uncertified breaches, failures."""
    r_s = summary["safety_m"]
    circle = f"r_s = {r_s:g} m" if r_s is not None else "r_s"
    parts = [
        f"{summary['violations_certified']} of {summary['certified']} certified runs breached "
        f"{circle} (closest approach {_m(summary['worst_closest_approach_certified_m'])})",
        f"{summary['violations_uncertified']} of {summary['uncertified']} uncertified runs did "
        f"(closest {_m(summary['worst_closest_approach_uncertified_m'])})",
    ]
    failed = summary["failed_runs"]
    tail = f"{failed} run{'s' if failed != 1 else ''} failed"
    if not summary["complete"]:
        tail += f"; {summary['runs']} of {summary['planned_runs']} planned runs are in the table"
    return "; ".join(parts) + f"; {tail}."


def exit_status(summary: Mapping[str, Any]) -> int:
    """0 when no certified run breached and none failed, else 1."""
    return 0 if summary["violations_certified"] == 0 and summary["failed_runs"] == 0 else 1


def reproduce_command(spec: SweepSpec, run: RunSpec) -> str:
    """The ``twin run`` command that repeats one run alone (every override, the derived seed)."""
    base = _display_path(spec.base)
    sets = [f"--set {shlex.quote(f'{key}={toml_value(value)}')}" for key, value in run.overrides]
    return " ".join(["twin run", shlex.quote(base), *sets])


def _display_path(path: Path) -> str:
    """Relative to the working folder when inside it, else absolute."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


# ----------------------------------------------------------------------------- writing


def write_json(path: Path, summary: Mapping[str, Any]) -> Path:
    """sweep.json, written to a temporary file first (a reader never sees half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def markdown(summary: Mapping[str, Any], figures: Sequence[str]) -> str:
    """report.md: the finding, a counts table, the figures, the breaches and the failures."""
    lines = [f"# Sweep `{summary['name']}`", "", f"**{summary['finding']}**", ""]
    lines += [
        f"Base scenario `{summary['base']}`, sweep seed {summary['seed']}: {summary['samples']} "
        f"sample(s) x {summary['grid_points']} grid point(s) = {summary['planned_runs']} runs; "
        f"{summary['runs']} in the table.",
        "",
        "| group | runs | failed | breached r_s | closest approach |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for group in summary["groups"]:
        lines.append(
            f"| {group['group']} | {group['runs']} | {group['failed']} | {group['breached']} "
            f"| {_m(group['closest_approach_m'])} |"
        )
    lines += ["", *_entries_text(summary["aux_entries"]), ""]
    lines += [f"![{Path(name).stem}]({name})" for name in figures]
    lines += ["", *_breach_section(summary), "", *_failure_section(summary), ""]
    execution = summary.get("execution") or {}
    if execution:
        shown = ", ".join(f"{k} {v}" for k, v in execution.items())
        lines += ["## Execution", "", shown, ""]
    return "\n".join(lines)


def _entries_text(entries: Mapping[str, Any]) -> list[str]:
    def side(name: str, label: str) -> str:
        group = entries[name]
        most = "n/a" if group["max_entries"] is None else group["max_entries"]
        return (f"| {label} | {group['runs']} | {group['at_most_once']} | "
                f"{group['more_than_once']} | {most} |")

    return [
        "## Auxiliary-circle entries against the kappa threshold",
        "",
        f"{entries['rule']}. Runs started in Theta, by regime "
        f"({entries['threshold_undefined']} finished runs outside Theta have no threshold):",
        "",
        "| kappa regime | runs | at most one entry | more than one | most entries |",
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
    from twin.sweep.plots import Panel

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
    from twin.sweep import plots

    r_s, r_a = sweep_circles(spec, runs)
    summary = _clean(summarise(spec, runs, rows, safety_m=r_s, execution=execution))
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
