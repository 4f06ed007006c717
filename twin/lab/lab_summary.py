"""The ``lab`` section of a lab run's summary.json, and the JSON-safe form of a summary."""

from __future__ import annotations

import math
from typing import Any

from twin.lab.frames import FrameReceiver
from twin.lab.runner_config import RunnerConfig


def lab_section(timing: dict[str, Any], receiver: FrameReceiver | None, interlock: str | None,
                stop_sent: bool, config: RunnerConfig) -> dict[str, Any]:
    """The loop's own timing (``LoopTiming.report()``), frames received and lost, the longest
    frame gap [s], the interlock that ended the run, whether the stop was sent, the endpoints."""
    return {
        **timing,
        "frames_received": receiver.received if receiver else 0,
        "frames_lost": receiver.lost if receiver else 0,
        "frame_gap_max_s": receiver.max_gap_s if receiver else None,
        "interlock": interlock,
        "stop_sent": stop_sent,
        "qtm": f"{config.qtm_host}:{config.qtm_port}",
        "robot": f"{config.robot_host}:{config.robot_port}",
        "body": config.body,
    }


def json_safe(value: Any) -> Any:
    """Replace NaN and infinities by None, recursively (summary.json forbids NaN)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
