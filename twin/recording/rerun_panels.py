"""The time-series panels of run.rrd: which series each shows, in which colour, from which column.

The paper's three panels (range, bearing, turn rate) come first (``PAPER_PANELS``); the
diagnostics (range rate, wheels, eta, barrier margin, and the researcher's own law columns when
the run has any) follow (``DIAGNOSTIC_PANELS``, ``run_panels``). One entity ``plots/<name>`` per
panel, one ``Scalars`` instance per series; constant reference lines are series too.

Every panel is drawn with min/max aggregation (``AGGREGATION``): where one pixel column holds
many ticks, rerun draws the least and the greatest of them, so a one-tick breach or a watchdog
stop shows on the whole-run view (rerun's default, the average, hides it). True quantities are
blue, measured or estimated ones pink, in every panel.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from twin.recording import (
    AUXILIARY_RGB,
    DESIRED_RGB,
    REFERENCE_RGB,
    RGB,
    ROBOT_RGB,
    SAFETY_RGB,
)
from twin.trace.columns import COLUMN_NAMES, RunInfo, law_column

Columns = Mapping[str, np.ndarray]
AGGREGATION = "MinMax"
"""rerun's aggregation policy of every series: keep the extremes behind each pixel."""
ESTIMATE_RGB: RGB = (235, 90, 190)
"""Measured or estimated quantities (pink); the true ones are ``ROBOT_RGB`` (blue)."""
TRUE_RANGE_RATE = "range_rate_true_mps"
"""The true range rate, shown beside the estimate when the trace has that column."""

LAW_PALETTE: tuple[tuple[str, RGB], ...] = (
    ("blue", (31, 119, 180)), ("orange", (255, 127, 14)), ("green", (44, 160, 44)),
    ("red", (214, 39, 40)), ("purple", (148, 103, 189)), ("brown", (140, 86, 75)),
    ("pink", (227, 119, 194)), ("grey", (127, 127, 127)), ("olive", (188, 189, 34)),
    ("cyan", (23, 190, 207)),
)


@dataclass(frozen=True)
class Constants:
    """Fixed numbers of a run drawn as reference lines: radii [m], delta [-], wheel limit [m/s],
    the bearing of the goal equilibrium [rad] (pi/2 clockwise, 3 pi/2 anticlockwise)."""

    desired_m: float
    auxiliary_m: float
    safety_m: float
    delta: float
    wheel_limit_mps: float
    goal_bearing_rad: float

    @classmethod
    def from_info(cls, info: RunInfo) -> Constants:
        g, controller = info.geometry, dict(info.scenario.get("controller", {}))
        direction = controller.get("direction", "cw")
        return cls(
            desired_m=float(g["desired_m"]),
            auxiliary_m=float(g["auxiliary_m"]),
            safety_m=float(g["safety_m"]),
            delta=float(controller.get("delta", math.nan)),
            wheel_limit_mps=float(g.get("wheel_limit_mps", math.nan)),
            goal_bearing_rad=math.pi / 2 if direction == "cw" else 3 * math.pi / 2,
        )


@dataclass(frozen=True)
class Series:
    """One line of a panel: legend label, colour, width [ui points], its values per row, and
    its opacity (0-255). A measured or estimated series comes before the true one, so the
    true line is drawn over it."""

    label: str
    color: RGB
    values: Callable[[Columns, Constants], np.ndarray | float]
    width: float = 1.5
    alpha: int = 255
    scales: bool = True
    """Whether the panel's y range is fitted to include this series (the wheel limits are not:
    the wheel panel is scaled to what the wheels do; its title gives the limit)."""


@dataclass(frozen=True)
class Panel:
    """One time-series view: entity ``plots/<name>`` with its series in order."""

    name: str
    title: str
    series: tuple[Series, ...]
    key: str = ""
    """The series' colours in words, shown after the title (the plots have no legend box, which
    would cover data in panels 200 px tall)."""

    @property
    def entity(self) -> str:
        return f"plots/{self.name}"

    @property
    def view_name(self) -> str:
        return f"{self.title}  ·  {self.key}" if self.key else self.title


def _col(name: str) -> Callable[[Columns, Constants], np.ndarray]:
    return lambda c, k: c[name]


def _const(attr: str, sign: float = 1.0) -> Callable[[Columns, Constants], float]:
    return lambda c, k: sign * getattr(k, attr)


def _barrier_margin(c: Columns, k: Constants) -> np.ndarray:
    """delta^2 - eta^2 (the BLF's denominator; it must stay positive) [-]."""
    return k.delta**2 - c["eta"] ** 2


def _ref(label: str, attr: str, color: RGB = REFERENCE_RGB, sign: float = 1.0,
         scales: bool = True) -> Series:
    return Series(label, color, _const(attr, sign), width=1.0, scales=scales)


def _range_rate_panel(true_column: bool) -> Panel:
    estimate = Series("dr/dt (estimate)", ESTIMATE_RGB, _col("range_rate_est_mps"), width=1.0)
    if not true_column:
        return Panel("range_rate", "ṙ estimate [m/s]", (estimate,), "pink")
    return Panel("range_rate", "ṙ [m/s]", (
        estimate,
        Series("dr/dt (true)", ROBOT_RGB, _col(TRUE_RANGE_RATE)),
    ), "true blue, est. pink")


PAPER_PANELS: tuple[Panel, ...] = (
    Panel("range", "Range r [m]", (
        Series("r (measured)", ESTIMATE_RGB, _col("range_meas_m"), width=1.0),
        Series("r (true)", ROBOT_RGB, _col("range_m")),
        _ref("r_d", "desired_m", DESIRED_RGB),
        _ref("r_a", "auxiliary_m", AUXILIARY_RGB),
        _ref("r_s", "safety_m", SAFETY_RGB),
    ), "true blue, measured pink; r_d {desired_m:.3g} green, r_a {auxiliary_m:.3g} orange, "
       "r_s {safety_m:.3g} red"),
    Panel("bearing", "Bearing θ [rad]", (
        Series("θ (true)", ROBOT_RGB, _col("bearing_rad")),
        _ref("goal θ", "goal_bearing_rad"),
    ), "θ blue, goal grey"),
    Panel("turn_rate", "Turn-rate command Ω [rad/s]", (
        Series("Ω", ROBOT_RGB, _col("turn_rate_cmd_radps")),
    )),
)

DIAGNOSTIC_PANELS: tuple[Panel, ...] = (
    _range_rate_panel(TRUE_RANGE_RATE in COLUMN_NAMES),
    Panel("wheels", "Wheel [m/s]", (
        Series("left command", (130, 180, 240), _col("wheel_left_cmd_mps"), width=1.0),
        Series("right command", (245, 150, 140), _col("wheel_right_cmd_mps"), width=1.0),
        Series("left rim", ROBOT_RGB, _col("wheel_left_mps")),
        Series("right rim", SAFETY_RGB, _col("wheel_right_mps")),
        _ref("+limit", "wheel_limit_mps", scales=False),
        _ref("-limit", "wheel_limit_mps", sign=-1.0, scales=False),
    ), "L blue R red, thin cmd"),
    Panel("eta", "η [-]", (
        Series("η (controller)", ESTIMATE_RGB, _col("eta"), width=1.0),
        Series("η (true)", ROBOT_RGB, _col("eta_true")),
        _ref("δ", "delta", SAFETY_RGB),
    ), "true blue, law's pink, δ red"),
    Panel("barrier_margin", "δ² − η² [-]", (
        Series("δ² − η²", ROBOT_RGB, _barrier_margin),
        Series("0", SAFETY_RGB, lambda c, k: 0.0, width=1.0),
    ), "must stay above red 0"),
)

PANELS: tuple[Panel, ...] = PAPER_PANELS + DIAGNOSTIC_PANELS
"""The panels of every run (a run with law columns has one more, see ``run_panels``)."""


def law_columns(info: RunInfo) -> tuple[str, ...]:
    """The trace columns (``law_<name>``) of a researcher's law's diagnostics
    (``RunInfo.law_columns`` holds the names), if any."""
    return tuple(law_column(name) for name in info.law_columns)


def law_panel(names: tuple[str, ...]) -> Panel:
    """One panel ``plots/law`` with a series per law column, in the order the law names them."""
    colours = [LAW_PALETTE[i % len(LAW_PALETTE)] for i in range(len(names))]
    pairs = list(zip(names, colours, strict=True))
    series = tuple(Series(name, rgb, _col(name)) for name, (_, rgb) in pairs)
    key = ", ".join(f"{name} {word}" for name, (word, _) in pairs)
    return Panel("law", "Law diagnostics", series, key)


def run_panels(info: RunInfo) -> tuple[Panel, ...]:
    """Every panel of this run that can have data: ``PANELS`` (without the barrier margin for
    a law that has no delta, such as Cao et al.'s), plus ``law_panel`` when the law logs
    columns."""
    names = law_columns(info)
    has_delta = math.isfinite(Constants.from_info(info).delta)
    panels = tuple(p for p in PANELS if has_delta or p.name != "barrier_margin")
    return panels + ((law_panel(names),) if names else ())


def panel_extent(panel: Panel, values: np.ndarray) -> tuple[float, float] | None:
    """The least and greatest finite value of the series that scale ``panel`` in ``values``
    (rows of ``panel_values``), or None when there is none."""
    mask = np.array([s.scales for s in panel.series], dtype=bool)
    chosen = values[:, mask] if values.ndim == 2 else values[mask]
    finite = chosen[np.isfinite(chosen)]
    if finite.size == 0:
        return None
    return float(finite.min()), float(finite.max())


def panel_values(panel: Panel, columns: Columns, constants: Constants) -> np.ndarray:
    """The (n, len(series)) values of one panel for the given rows."""
    n = len(columns["t_ns"])
    out = np.empty((n, len(panel.series)), dtype=np.float64)
    for j, series in enumerate(panel.series):
        out[:, j] = series.values(columns, constants)
    return out
