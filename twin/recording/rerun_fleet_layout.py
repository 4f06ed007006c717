"""What a fleet's run.rrd shows (docs/fleet.md, "Recordings"): the robots' colours, the plots
(one series per robot), the static scene and the stored blueprint.

Entities (``world`` z-up, metres; timeline ``sim_time``):

- ``world/target``, ``world/circles/...``: H and the circles once, as one robot's run.rrd
  (``rerun_scene``); a moving H's translation per tick comes from the first robot's rows.
- ``world/robots/<name>/pose``: the robot's frame (Transform3D per tick) holding ``body`` (a
  cylinder in the robot's colour, labelled with its name) and ``heading`` (an arrow);
  ``world/robots/<name>/trail``: its trail, two-point strips per tick in its colour.
- ``plots/<panel>/<name>``: one ``Scalars`` series per robot (its colour, its name), and
  ``plots/<panel>/refs`` the panel's reference lines (r_d, r_a, r_s; the goal bearing; delta) at
  the first robot's ticks; ``plots/robot_distance/min``: the least centre distance between two
  robots at each MoCap capture, and ``plots/robot_distance/contact`` the contact distance.
- ``events``, ``events_so_far``, ``run/info``, ``run/summary`` as one robot's run.rrd; an
  event's message starts with its robot's name.

Blueprint: the arena from above (framing every robot's path at close) over the events; on the
right two tabs, each three panels tall: range, bearing, turn rate; robot distance, eta, range
rate. The keys after the titles name each robot's colour.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import rerun.blueprint as rrb

from twin.recording import (
    AUXILIARY_RGB,
    DESIRED_RGB,
    REFERENCE_RGB,
    RGB,
    SAFETY_RGB,
    robot_colour,
)
from twin.recording.rerun_blueprint import (
    events_view,
    plot_height_px,
    readable_range,
    time_series_view,
    top_view_eye,
)
from twin.recording.rerun_columns import EVENTS_SO_FAR
from twin.recording.rerun_panels import Constants, Panel
from twin.trace.columns import RunInfo

CONTACT_RGB: RGB = SAFETY_RGB
DISTANCE_RGB: RGB = (128, 128, 128)
"""Mid grey: reads on the viewer's dark and light themes."""
DISTANCE_PANEL = "robot_distance"
FIRST_TAB = "Fleet: r, θ, Ω  (time: +1m = 60 s)"
SECOND_TAB = "Distances, η, ṙ"


@dataclass(frozen=True)
class Reference:
    """A constant line of a fleet panel: label, colour, value from the run's ``Constants``."""

    label: str
    color: RGB
    value: Callable[[Constants], float]


@dataclass(frozen=True)
class FleetPanel:
    """A time-series panel with one series per robot from trace column ``column``, and its
    reference lines."""

    name: str
    title: str
    column: str
    refs: tuple[Reference, ...] = ()
    refs_key: str = ""

    @property
    def entity(self) -> str:
        return f"plots/{self.name}"

    def robot_entity(self, robot: str) -> str:
        return f"plots/{self.name}/{robot}"

    @property
    def refs_entity(self) -> str:
        return f"plots/{self.name}/refs"


FLEET_PANELS: tuple[FleetPanel, ...] = (
    FleetPanel("range", "Range r [m]", "range_m", (
        Reference("r_d", DESIRED_RGB, lambda k: k.desired_m),
        Reference("r_a", AUXILIARY_RGB, lambda k: k.auxiliary_m),
        Reference("r_s", SAFETY_RGB, lambda k: k.safety_m),
    ), "r_d green, r_a orange, r_s red"),
    FleetPanel("bearing", "Bearing θ [rad]", "bearing_rad", (
        Reference("goal θ", REFERENCE_RGB, lambda k: k.goal_bearing_rad),
    ), "goal grey"),
    FleetPanel("turn_rate", "Turn-rate command Ω [rad/s]", "turn_rate_cmd_radps"),
    FleetPanel("eta", "η (controller) [-]", "eta", (
        Reference("δ", SAFETY_RGB, lambda k: k.delta),
    ), "δ red"),
    FleetPanel("range_rate", "ṙ estimate [m/s]", "range_rate_est_mps"),
)
FIRST_TAB_PANELS = ("range", "bearing", "turn_rate")


def fleet_panels(info: RunInfo) -> tuple[FleetPanel, ...]:
    """The panels of this fleet (the eta panel's delta line only where delta is a number)."""
    has_delta = math.isfinite(Constants.from_info(info).delta)
    return tuple(p if has_delta or p.name != "eta" else FleetPanel(p.name, p.title, p.column)
                 for p in FLEET_PANELS)


def robots_key(robots: Sequence[str]) -> str:
    """``khepera_a blue, khepera_b magenta``: the robots' colours in words."""
    return ", ".join(f"{name} {robot_colour(i)[0]}" for i, name in enumerate(robots))


def distance_view_panel(contact_m: float) -> Panel:
    """The minimum robot distance panel as a view (``plots/robot_distance``)."""
    return Panel(DISTANCE_PANEL, "Least robot centre distance [m]", (),
                 f"least grey, contact {contact_m:.3g} m red")


def view_panels(info: RunInfo, panels: Sequence[FleetPanel],
                contact_m: float) -> dict[str, Panel]:
    """Each panel as a ``rerun_panels.Panel`` (entity, title, key) for ``time_series_view``."""
    key = robots_key(info.robots)
    out = {p.name: Panel(p.name, p.title, (), "; ".join(k for k in (key, p.refs_key) if k))
           for p in panels}
    out[DISTANCE_PANEL] = distance_view_panel(contact_m)
    return out


def fleet_ranges(extents: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Readable y ranges (``readable_range``) of the panels with data, three to a tab."""
    return {name: readable_range(*extent, plot_height_px(3)) for name, extent in extents.items()}


def fleet_blueprint(info: RunInfo, panels: Sequence[FleetPanel], contact_m: float,
                    y_ranges: Mapping[str, tuple[float, float]] | None = None,
                    path_xy: np.ndarray | None = None, active_tab: int = 0) -> rrb.Blueprint:
    """The layout of the module docstring; ``path_xy``: every robot's path [m] (the arena
    frames it whole); ``y_ranges`` by panel name (absent: rerun fits it); ``active_tab`` 0
    opens on range, bearing and turn rate, 1 on distances, eta and range rate."""
    ranges = dict(y_ranges or {})
    views = view_panels(info, panels, contact_m)
    first = [n for n in FIRST_TAB_PANELS if n in views]
    second = [DISTANCE_PANEL] + [n for n in views if n not in first and n != DISTANCE_PANEL]
    arena = rrb.Spatial3DView(
        name="Arena (top view)", origin="world", eye_controls=top_view_eye(info, path_xy),
        line_grid=rrb.LineGrid3D(visible=False),
        time_ranges=rrb.VisibleTimeRange(
            "sim_time", start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.cursor_relative()),
    )
    docs = rrb.Tabs(
        rrb.TextDocumentView(name="Events so far", origin=EVENTS_SO_FAR),
        events_view(),
        rrb.TextDocumentView(name="Summary", origin="run/summary"),
        rrb.TextDocumentView(name="Run info", origin="run/info"),
    )

    def tab(names: list[str], title: str) -> rrb.Vertical:
        return rrb.Vertical(*(time_series_view(views[n], info, ranges.get(n)) for n in names),
                            name=title)

    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(arena, docs, row_shares=[2, 1]),
                       rrb.Tabs(tab(first, FIRST_TAB), tab(second, SECOND_TAB),
                                active_tab=active_tab),
                       column_shares=[9, 11]),
        rrb.TimePanel(state="collapsed", timeline="sim_time"),
        rrb.BlueprintPanel(state="hidden"),
        rrb.SelectionPanel(state="hidden"),
    )


def panel_entities(panels: Sequence[FleetPanel], robots: Sequence[str]) -> dict[str, list[str]]:
    """Every Scalars entity of each panel (its robots' series, its reference lines), by name."""
    out = {p.name: [p.robot_entity(n) for n in robots] + ([p.refs_entity] if p.refs else [])
           for p in panels}
    out[DISTANCE_PANEL] = [f"plots/{DISTANCE_PANEL}/min", f"plots/{DISTANCE_PANEL}/contact"]
    return out
