"""FIT.toml (the fitted keys in their sections, for ``--overrides``), its JSON report and the
plot of the latency profiles (FIT.png)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from twin.fit.calibrate import FitResult


def fit_tables(result: FitResult) -> dict[str, dict[str, float]]:
    """``{"link": {"latency_s": ...}, "robot_model": {...}}``: the identifiable keys only."""
    tables: dict[str, dict[str, float]] = {}
    for dotted, value in result.fitted().items():
        section, key = dotted.split(".")
        tables.setdefault(section, {})[key] = float(f"{value:.6g}")
    return tables


def fit_outputs(path: Path) -> list[Path]:
    """Every file ``write_fit`` writes for ``--out path``: FIT.toml, FIT.json, FIT.png."""
    return [path, path.with_suffix(".json"), path.with_suffix(".png")]


def write_fit(path: Path, result: FitResult, runs: list[str],
              validation: dict[str, Any] | None = None) -> Path:
    """Write FIT.toml at ``path``, the whole report beside it (``.json``, with the validation
    on held-out runs) and the profiles' plot (``.png``); returns the report's path. The
    TOML's comments say what was fitted and what was not identifiable."""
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
    report: dict[str, Any] = {"runs": runs, "fit_toml": str(path), **result.report(),
                              "validation": validation}
    report_path.write_text(json.dumps(_finite(report), indent=2) + "\n", encoding="utf-8")
    plot_profiles(path.with_suffix(".png"), result)
    return report_path


def plot_profiles(path: Path, result: FitResult) -> None:
    """The cost profile along each latency the global search scanned, with its best cell,
    the fitted value and any second minimum within the noise."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    profiles = result.profiles or ()
    fig, axes = plt.subplots(max(1, len(profiles)), 1, figsize=(8, 3.2 * max(1, len(profiles))),
                             squeeze=False)
    fitted = dict(zip(result.keys, result.values, strict=True))
    for ax, profile in zip(axes[:, 0], profiles, strict=False):
        grid = 1000 * np.asarray(profile.grid_s)
        cost = np.asarray(profile.cost, dtype=float)
        ax.plot(grid, cost, "-", lw=1.2, label="screening cost")
        low = float(np.nanmin(cost)) if np.isfinite(cost).any() else 0.0
        ax.axhline(low + profile.threshold, color="0.6", ls=":", lw=1,
                   label="best + noise (9 S_min / G)")
        ax.axvline(1000 * profile.best_s, color="C1", ls="--", lw=1, label="best cell")
        if profile.key in fitted:
            ax.axvline(1000 * fitted[profile.key], color="C2", lw=1, label="fitted")
        for value, c in profile.rivals:
            ax.plot(1000 * value, c, "rv", ms=8, label="second minimum within the noise")
        ax.set_xlabel(f"{profile.key} [ms]")
        ax.set_ylabel("cost")
        ax.set_yscale("log")
        ax.set_title(profile.note, fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    if not profiles:
        axes[0, 0].text(0.5, 0.5, "no latency was fitted: no profile", ha="center")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def format_validation(validation: dict[str, Any]) -> str:
    """The held-out runs' replay errors before -> after, one line each."""
    lines = [f"  validation on data the fit did not see (H = {validation['horizon_s']:g} s):"]
    for item in validation["runs"]:
        b, a = item["before"], item["after"]
        lines.append(
            f"    {item['run']}: {item['segments']} segments, position "
            f"{1000 * b['position_m']:.2f} -> {1000 * a['position_m']:.2f} mm, wheel "
            f"{1000 * b['wheel_mps']:.2f} -> {1000 * a['wheel_mps']:.2f} mm/s "
            f"(x{item['fall']['position_m']:.1f} / x{item['fall']['wheel_mps']:.1f} smaller)")
    return "\n".join(lines)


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
    for profile in result.profiles:
        rivals = ("; second minima within the noise at " + ", ".join(
            f"{1000 * v:.0f} ms" for v, _ in profile.rivals) + " (fitted from too)"
            if profile.rivals else "; no second minimum within the noise")
        lines.append(f"  global search {profile.key}: best cell {1000 * profile.best_s:.0f} ms "
                     f"of {1000 * profile.grid_s[0]:.0f}-{1000 * profile.grid_s[-1]:.0f} ms"
                     + rivals)
    for text in result.ambiguous:
        lines.append(f"  SECOND MINIMUM within the noise: {text}")
    b, a = result.before, result.after
    lines.append(f"  residual RMS before -> after: position {1000 * b['position_m']:.2f} -> "
                 f"{1000 * a['position_m']:.2f} mm, heading "
                 f"{math.degrees(b['heading_rad']):.3f} -> {math.degrees(a['heading_rad']):.3f}"
                 f" deg, wheel {1000 * b['wheel_mps']:.2f} -> {1000 * a['wheel_mps']:.2f} mm/s")
    return "\n".join(lines)
