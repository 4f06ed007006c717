"""What a sweep found, counted from the rows of ``results.csv``: the ``sweep.json`` dict.

Definitions (every count is over the rows of ``results.csv``):

- failed: status is not ``ok`` (the run raised, or reported an error such as divergence);
- breached: status ``ok`` and ``safe`` false (closest approach ``min_range_m`` < r_s);
- certified / in Theta: the row's ``certified`` / ``in_theta`` flags;
- entries against the threshold: Theorem 6 as printed predicts at most one entry into C_a when
  ``kappa_ratio`` = kappa / (k V delta^2 exp(-2 W(0))) >= 1; the proof supports it only for
  kappa >= k V delta^2 (``single_entry_proven``), see ``control.certificate``.
"""

from __future__ import annotations

import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twin.scenario.overrides import UNSET
from twin.sweeps.fleet_counts import fleet_counts, fleet_sentence
from twin.sweeps.intervals import wilson
from twin.sweeps.spec import RunSpec, SweepSpec, toml_value
from twin.sweeps.table import is_breach, is_failed, is_number

Row = Mapping[str, Any]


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
    outside = [r for r in rows if r.get("in_theta") is False]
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
        "theta_undefined": sum(r.get("in_theta") is None for r in rows),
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
    block = fleet_counts(rows, grid_groups(spec, runs, rows))
    if block is not None:
        summary["fleet"] = block
    summary["finding"] = finding(summary)
    return summary


def grid_groups(spec: SweepSpec, runs: Sequence[RunSpec], rows: Sequence[Row]
                ) -> dict[str, list[Row]]:
    """The rows of each grid point, under the point's ``key = value, ...`` (the sweep's name
    without a grid)."""
    count = spec.grid_points
    groups: dict[str, list[Row]] = {}
    for g, run in enumerate(runs[:count]):
        label = ", ".join(f"{k} = {toml_value(v)}" for k, v in run.swept[: len(spec.grid)])
        groups[label or spec.name] = [r for r in rows if r["run"] % count == g]
    return groups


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


def format_m(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f} m"


def _breach_share(summary: Mapping[str, Any], group_name: str) -> str:
    """``0/23 finished: 0 %, 95 % CI 0-14 %``: a group's breach rate over its finished runs."""
    group = next(g for g in summary["groups"] if g["group"] == group_name)
    finished = group["runs"] - group["failed"]
    return f"{group['breached']}/{finished} finished: " \
        f"{wilson(group['breached'], finished).short()}"


def finding(summary: Mapping[str, Any]) -> str:
    """One sentence: certified breaches (with the breach rate of the finished runs and its 95 %
    Wilson interval), closest approach, uncertified breaches (the same), failures."""
    r_s = summary["safety_m"]
    circle = f"r_s = {r_s:g} m" if r_s is not None else "r_s"
    parts = [
        f"{summary['violations_certified']} of {summary['certified']} certified runs breached "
        f"{circle} ({_breach_share(summary, 'certified')}; closest approach "
        f"{format_m(summary['worst_closest_approach_certified_m'])})",
        f"{summary['violations_uncertified']} of {summary['uncertified']} uncertified runs did "
        f"({_breach_share(summary, 'not certified')}; closest "
        f"{format_m(summary['worst_closest_approach_uncertified_m'])})",
    ]
    failed = summary["failed_runs"]
    tail = f"{failed} run{'s' if failed != 1 else ''} failed"
    if not summary["complete"]:
        tail += f"; {summary['runs']} of {summary['planned_runs']} planned runs are in the table"
    text = "; ".join(parts) + f"; {tail}."
    if summary.get("fleet"):
        text += " " + fleet_sentence(summary["fleet"])
    return text


def exit_status(summary: Mapping[str, Any]) -> int:
    """0 when no certified run breached and none failed, else 1."""
    return 0 if summary["violations_certified"] == 0 and summary["failed_runs"] == 0 else 1


def reproduce_command(spec: SweepSpec, run: RunSpec) -> str:
    """The ``twin run`` command that repeats one run alone (every override, the derived seed)."""
    base = _display_path(spec.base)
    sets = [f"--unset {shlex.quote(key)}" if value is UNSET
            else f"--set {shlex.quote(f'{key}={toml_value(value)}')}"
            for key, value in run.overrides]
    return " ".join(["twin run", shlex.quote(base), *sets])


def _display_path(path: Path) -> str:
    """Relative to the working folder when inside it, else absolute."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
