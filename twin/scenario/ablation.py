"""The ``[ablation]`` section: what the offline twin substitutes for the estimator's (r, rdot)
before the law sees them, to find which part of the estimate breaks the guarantee
(docs/ranging-finding.md). Off by default; the lab has no ground truth, so only the offline
loop honours it (``twin.sim.ablation``) and the compiled loop refuses it.

``ablation.mode``:

- ``"none"`` (default): the law gets the estimator's (r, rdot);
- ``"range_noise_only"``: the estimator's r with the true rdot;
- ``"rate_noise_only"``: the true r with the estimator's rdot;
- ``"delay_only"``: the true (r, rdot) as they were ``ablation.delay_s`` [s] earlier.

"True" is the plant's ground truth at the tick: r = |p - H| [m], rdot = -v cos(theta) [m/s]
with v the mean rim speed, the trace's ``range_m`` and ``range_rate_true_mps``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from twin.errors import ScenarioError

ABLATION_MODES = ("none", "range_noise_only", "rate_noise_only", "delay_only")
"""The values of ``ablation.mode``."""


@dataclass(frozen=True)
class AblationConfig:
    """What the law gets instead of the estimator's (r, rdot): ``mode`` (``ABLATION_MODES``),
    ``delay_s`` [s] the age of the true values with ``mode = "delay_only"`` (0 otherwise)."""

    mode: str = "none"
    delay_s: float = 0.0

    @property
    def active(self) -> bool:
        """Whether anything is substituted (every mode but ``"none"``)."""
        return self.mode != "none"

    def to_dict(self) -> dict[str, Any]:
        """What ``summary.json`` records of an active ablation."""
        return {"mode": self.mode, "delay_s": self.delay_s}


def ablation_config(table: dict[str, Any], duration_s: float) -> AblationConfig:
    """``[ablation]`` checked: a known mode; ``delay_s`` in [0, duration_s), read only by
    ``mode = "delay_only"``. ``ScenarioError(key, value, rule)`` otherwise."""
    mode = "none" if table["mode"] is None else table["mode"]
    if mode not in ABLATION_MODES:
        shown = ", ".join(f'"{m}"' for m in ABLATION_MODES)
        raise ScenarioError("ablation.mode", mode, f"must be one of {shown}")
    delay = table["delay_s"]
    if delay is None:
        return AblationConfig(mode, 0.0)
    if mode != "delay_only":
        raise ScenarioError("ablation.delay_s", delay,
                            f'is read only by ablation.mode = "delay_only" (mode is "{mode}")')
    if not 0.0 <= delay < duration_s:
        raise ScenarioError("ablation.delay_s", delay,
                            f"must be in [0, duration_s = {duration_s:g}) s")
    return AblationConfig(mode, float(delay))
