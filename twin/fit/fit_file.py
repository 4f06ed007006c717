"""FIT.toml (the fitted keys in their sections, for ``--overrides``) and its JSON report."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import tomli_w

from twin.fit.calibrate import FitResult


def fit_tables(result: FitResult) -> dict[str, dict[str, float]]:
    """``{"link": {"latency_s": ...}, "robot_model": {...}}``: the identifiable keys only."""
    tables: dict[str, dict[str, float]] = {}
    for dotted, value in result.fitted().items():
        section, key = dotted.split(".")
        tables.setdefault(section, {})[key] = float(f"{value:.6g}")
    return tables


def write_fit(path: Path, result: FitResult, runs: list[str]) -> Path:
    """Write FIT.toml at ``path`` and the whole report beside it (``.json``); returns the
    report's path. The TOML's comments say what was fitted and what was not identifiable."""
    lines = [f"# twin calibrate: {len(runs)} lab run(s), H = {result.horizon_s:g} s, "
             f"{result.samples} residuals",
             *(f"#   {run}" for run in runs)]
    for key, value, se, ok in zip(result.keys, result.values, result.std_errors,
                                  result.identifiable, strict=True):
        state = "fitted" if ok else "NOT IDENTIFIABLE from these runs; left out"
        lines.append(f"# {key} = {value:.6g} +- {se:.2g} ({state})")
    if result.misfit:
        lines.append(f"# WARNING: {result.misfit}")
    body = tomli_w.dumps(fit_tables(result))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n\n" + body, encoding="utf-8")
    report_path = path.with_suffix(".json")
    report: dict[str, Any] = {"runs": runs, "fit_toml": str(path), **result.report()}
    report_path.write_text(json.dumps(_finite(report), indent=2) + "\n", encoding="utf-8")
    return report_path


def _finite(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def format_fit(result: FitResult) -> str:
    """The terminal table: each key's start, fit, standard error; residuals before / after."""
    lines = [f"twin calibrate: H = {result.horizon_s:g} s, {result.samples} residuals, "
             f"{result.evaluations} replays",
             f"  {'key':<38} {'start':>11} {'fitted':>11} {'std error':>10}"]
    for key, x0, x, se, ok in zip(result.keys, result.initial, result.values,
                                  result.std_errors, result.identifiable, strict=True):
        note = "" if ok else "  not identifiable (left out of the fit file)"
        lines.append(f"  {key:<38} {x0:>11.6g} {x:>11.6g} {se:>10.2g}{note}")
    lines.append(f"  (times are known to +-{1000 * result.timing_resolution_s:.2f} ms at best: "
                 "the replay's timing resolution)")
    b, a = result.before, result.after
    lines.append(f"  residual RMS before -> after: position {1000 * b['position_m']:.2f} -> "
                 f"{1000 * a['position_m']:.2f} mm, heading "
                 f"{math.degrees(b['heading_rad']):.3f} -> {math.degrees(a['heading_rad']):.3f}"
                 f" deg, wheel {1000 * b['wheel_mps']:.2f} -> {1000 * a['wheel_mps']:.2f} mm/s")
    return "\n".join(lines)
