"""``twin replay``: the H-second prediction errors of the twin against a lab run.

For each horizon H (default 1, 2, 5 s) the run is replayed open loop with restarts from the
measured state every H seconds (``replay_sim.predict``), and the errors against the lab's MoCap
and ``E`` readings are summarised: position |p_twin - p_mocap| [m], heading [rad], encoder rim
speed [m/s], as RMS and max over every sample of every segment, plus the RMS of the position
error at each segment's last frame (the H-second error proper). ``replay.json`` holds them;
``replay.png`` shows the errors against the time since the restart.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twin.errors import ScenarioError
from twin.fit.lab_run import LabRun
from twin.fit.replay_sim import (
    Plan,
    Predictions,
    heading_error,
    make_plan,
    position_error,
    predict,
)
from twin.scenario import Scenario

DEFAULT_HORIZONS_S = (1.0, 2.0, 5.0)
REPLAY_JSON = "replay.json"
REPLAY_PNG = "replay.png"


def _rms(values: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(values * values))) if values.size else None


def _max(values: np.ndarray) -> float | None:
    return float(np.max(np.abs(values))) if values.size else None


def horizon_errors(pred: Predictions) -> dict[str, Any]:
    """The figures of one horizon (see the module docstring); None where nothing was sampled."""
    position = position_error(pred)
    heading = heading_error(pred)
    wheel = np.concatenate([pred.left_pred - pred.left_meas, pred.right_pred - pred.right_meas])
    ends = []
    since = pred.frame_since_s
    starts = np.flatnonzero(np.diff(since, prepend=np.inf) < 0)  # a new segment starts over
    for a, b in zip(starts, [*starts[1:], since.size], strict=True):
        if b > a:
            ends.append(position[b - 1])
    return {
        "segments": int(pred.segments.size),
        "frames": int(position.size),
        "readings": int(pred.left_pred.size),
        "position_rms_m": _rms(position), "position_max_m": _max(position),
        "position_end_rms_m": _rms(np.asarray(ends)),
        "heading_rms_rad": _rms(heading), "heading_max_rad": _max(heading),
        "wheel_rms_mps": _rms(wheel), "wheel_max_mps": _max(wheel),
    }


def supported(run: LabRun, scenario: Scenario, horizons_s: Sequence[float]
              ) -> tuple[dict[float, Plan], dict[str, str]]:
    """The horizons this run supports (at least one segment with a measured restart state and
    no stall) with their plans, and the skipped ones with the reason."""
    plans, skipped = {}, {}
    length = min(run.end_s, float(run.reading_s[-1])) - float(run.command_send_s[0])
    for h in horizons_s:
        plan = make_plan(run, scenario, float(h))
        if plan.starts:
            plans[float(h)] = plan
            continue
        skipped[f"{h:g}"] = (f"no {h:g} s segment: the run's {length:.1f} s hold none without a "
                             "stall, a frame gap or a missing restart state "
                             "(docs/sim-to-real.md, section 3)")
    return plans, skipped


def replay(run: LabRun, scenario: Scenario, horizons_s: Sequence[float] = DEFAULT_HORIZONS_S
           ) -> tuple[dict[str, Any], dict[float, Predictions]]:
    """The report (``replay.json``'s content) and each supported horizon's predictions;
    ``ScenarioError`` when the run supports none of them."""
    plans, skipped = supported(run, scenario, horizons_s)
    if not plans:
        raise ScenarioError("--horizons", ",".join(f"{h:g}" for h in horizons_s),
                            f"{run.path} holds no replay segment for any of them: "
                            + "; ".join(skipped.values()))
    preds = {h: predict(run, scenario, h, plan) for h, plan in plans.items()}
    report = {
        "lab_run": str(run.path),
        "scenario": scenario.name,
        "robot_model": {k: getattr(scenario.robot_model, k)
                        for k in scenario.robot_model.__dataclass_fields__},
        "link_latency_s": scenario.link.latency_s,
        "mocap_latency_s": scenario.mocap.latency_s,
        "horizons": {f"{h:g}": horizon_errors(p) for h, p in preds.items()},
        "skipped_horizons": skipped,
    }
    return report, preds


def write_replay(out_dir: Path, report: dict[str, Any], preds: dict[float, Predictions]) -> None:
    """``replay.json`` and ``replay.png`` in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / REPLAY_JSON).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    _figure(out_dir / REPLAY_PNG, preds, report["scenario"])


def _figure(path: Path, preds: dict[float, Predictions], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for h, p in sorted(preds.items(), reverse=True):
        label = f"H = {h:g} s"
        axes[0].plot(p.frame_since_s, 1000 * position_error(p), ".", ms=2, label=label)
        axes[1].plot(p.frame_since_s, np.degrees(heading_error(p)), ".", ms=2, label=label)
        wheel = np.hypot(p.left_pred - p.left_meas, p.right_pred - p.right_meas) / math.sqrt(2)
        axes[2].plot(p.reading_since_s, 1000 * wheel, ".", ms=2, label=label)
    axes[0].set_ylabel("position error [mm]")
    axes[1].set_ylabel("heading error [deg]")
    axes[2].set_ylabel("wheel speed error [mm/s]")
    axes[2].set_xlabel("time since restart from the measured state [s]")
    axes[0].set_title(f"twin replay of a lab run ({title}): prediction errors")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper left", markerscale=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def format_replay(report: dict[str, Any]) -> str:
    """The terminal table: one line per horizon."""
    lines = [f"twin replay {report['lab_run']}: prediction errors against MoCap and E readings",
             "   H [s]  segments   pos RMS / max [mm]   end RMS [mm]   heading RMS / max [deg]"
             "   wheel RMS / max [mm/s]"]
    mm = lambda v: "n/a" if v is None else f"{1000 * v:.2f}"  # noqa: E731
    deg = lambda v: "n/a" if v is None else f"{math.degrees(v):.3f}"  # noqa: E731
    for h, e in report["horizons"].items():
        lines.append(
            f"  {h:>6}  {e['segments']:>8}   {mm(e['position_rms_m']):>7} / "
            f"{mm(e['position_max_m']):<7}    {mm(e['position_end_rms_m']):>9}      "
            f"{deg(e['heading_rms_rad']):>7} / {deg(e['heading_max_rad']):<7}"
            f"          {mm(e['wheel_rms_mps']):>6} / {mm(e['wheel_max_mps'])}")
    for h, why in report.get("skipped_horizons", {}).items():
        lines.append(f"  {h:>6}  skipped: {why}")
    return "\n".join(lines)
