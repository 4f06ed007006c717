"""A law package outside the repository, written into a tmp folder for the law-interface tests."""

from __future__ import annotations

import os
import sys
from pathlib import Path

LAW_SOURCE = '''
"""Test laws: a plain function with diagnostics, and a class with state."""
import math


def turn(m):
    V, c = m.speed_mps, m.circles
    e = m.range_m - c.desired_m
    period = m.period_s if m.period_s == m.period_s else 0.0
    w = (-V / c.desired_m - m.params["a"] * e - m.params["b"] * m.range_rate_mps
         + 1e-3 * math.sin(m.t_s) + 0.01 * period)
    return w, {"e": e, "t": m.t_s}


turn.diagnostics = ("e", "t")


def _check(params):
    if not params.get("b", 1.0) > 0:
        raise ValueError("b must be > 0")


turn.check_params = _check


class Counter:
    diagnostics = ("resets", "calls")

    def __init__(self, params, context):
        if "gain" not in params:
            raise ValueError("needs a gain")
        self.gain, self.resets, self.calls = float(params["gain"]), 0, 0

    def reset(self):
        self.resets += 1
        self.calls = 0

    def __call__(self, m):
        self.calls += 1
        e = m.range_m - m.circles.desired_m
        w = -m.speed_mps / m.circles.desired_m - self.gain * e - 2.0 * m.range_rate_mps
        return w, {"resets": self.resets, "calls": self.calls}


def bad_output(m):
    return float("nan")
'''

SCENARIO = """name = "user_law"
duration_s = {duration_s}
seed = 4

[robot]
x_m = 1.0
y_m = 0.8
bearing_deg = 38.0
speed_mps = 0.6

[circles]
desired_m = 1.0
auxiliary_m = 0.7
safety_m = 0.4

[controller]
law = "{law}"
jitter_s = 0.004

[controller.params]
{params}

[mocap]
position_noise_m = 0.001
dropout_rate = 0.05
dropout_burst_s = 0.08
"""


def write_law_package(root: Path) -> Path:
    """``root/laws/usrlaw.py``; returns the folder to put on PYTHONPATH."""
    folder = root / "laws"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "usrlaw.py").write_text(LAW_SOURCE, encoding="utf-8")
    return folder


def write_scenario(root: Path, law: str = "usrlaw:turn", params: str = "a = 0.5\nb = 1.5",
                   duration_s: float = 20.0, name: str = "user_law.toml") -> Path:
    path = root / name
    path.write_text(SCENARIO.format(law=law, params=params, duration_s=duration_s),
                    encoding="utf-8")
    return path


def env_with(folder: Path) -> dict[str, str]:
    """The environment of a ``twin`` subprocess that finds the law through PYTHONPATH."""
    old = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": str(folder) + (os.pathsep + old if old else "")}


TWIN = [str(Path(sys.executable).with_name("twin"))]
