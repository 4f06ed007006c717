"""``twin serve``'s ground truth: one row per published frame (``truth.csv``) and the serve
report (``serve.json``) beside it."""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

TRUTH_COLUMNS = (
    "t_s", "x_m", "y_m", "yaw_rad", "range_m", "wheel_left_mps", "wheel_right_mps",
    "cmd_left_units", "cmd_right_units", "frame_lost", "publish_late_s",
)
"""The columns of ``truth.csv`` (SI units; commands in Khepera speed units)."""


def write_truth(path: str | Path, rows: Iterable[Sequence[float]],
                report: Mapping[str, Any] | None) -> Path:
    """Write ``rows`` (``TRUTH_COLUMNS``) to ``path`` and ``report`` as ``serve.json`` beside it
    (None: no serve.json; a fleet's per-robot truth files)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="\n", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(TRUTH_COLUMNS)
        writer.writerows([f"{v:.9g}" for v in row] for row in rows)
    if report is not None:
        (path.parent / "serve.json").write_text(json.dumps(dict(report), indent=2) + "\n")
    return path
