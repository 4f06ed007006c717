"""The stored blueprint of run.rrd: what the viewer shows when it opens the file.

Left: the arena seen from above (top 2/3) over the events table, with the summary and run info
as tabs. Right: two tabs: the paper's three panels (range, bearing, turn rate), each about a
third of the window's height, and the diagnostics (range rate, wheels, eta, barrier margin and
the law's own columns). Every time-series view shows the whole run, 0 to ``duration_s``, whatever
the time cursor (``time_axis_range``); the arena accumulates the trail from the start to the
cursor. Time, blueprint and selection panels start collapsed or hidden to give the views room.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import rerun.blueprint as rrb

from twin.recording.rerun_columns import TIMELINE
from twin.recording.rerun_panels import Panel, run_panels
from twin.trace.columns import RunInfo

PAPER_TAB = "Paper: r, θ, Ω"
DIAGNOSTICS_TAB = "Diagnostics"


def time_axis_range(info: RunInfo) -> tuple[float, float]:
    """The default x range of every time-series view: the whole run [s]."""
    return 0.0, float(info.duration_s)


def time_series_view(panel: Panel, info: RunInfo) -> rrb.TimeSeriesView:
    """One panel over the whole run, all its data visible, no legend box over the curves."""
    start, end = time_axis_range(info)
    return rrb.TimeSeriesView(
        name=panel.view_name,
        origin=panel.entity,
        axis_x=rrb.TimeAxis(
            link="Independent",
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.absolute(seconds=start),
                end=rrb.TimeRangeBoundary.absolute(seconds=end),
            ),
        ),
        plot_legend=rrb.PlotLegend(visible=False),
        time_ranges=rrb.VisibleTimeRange(
            TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
        ),
    )


def events_view() -> rrb.TextLogView:
    """The events table: level, then the text (which starts with the time, see
    ``rerun_scene.event_text``); no entity column, no time column (too narrow to read)."""
    return rrb.TextLogView(
        name="Events",
        origin="events",
        columns=rrb.archetypes.TextLogColumns(
            timeline_columns=[rrb.encodings.TimelineColumn(TIMELINE, visible=False)],
            text_log_columns=[
                rrb.encodings.TextLogColumn("LogLevel"),
                rrb.encodings.TextLogColumn("Body"),
                rrb.encodings.TextLogColumn("EntityPath", visible=False),
            ],
        ),
    )


def build_blueprint(info: RunInfo, panels: Sequence[Panel] | None = None,
                    active_tab: int = 0) -> rrb.Blueprint:
    """The layout described in the module docstring, for this run's panels; ``active_tab``
    0 opens on the paper's panels, 1 on the diagnostics."""
    panels = run_panels(info) if panels is None else tuple(panels)
    paper = [p for p in panels if p.name in ("range", "bearing", "turn_rate")]
    diagnostics = [p for p in panels if p not in paper]
    arena = rrb.Spatial3DView(
        name="Arena (top view)",
        origin="world",
        eye_controls=top_view_eye(info),
        time_ranges=rrb.VisibleTimeRange(
            TIMELINE,
            start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        ),
    )
    docs = rrb.Tabs(
        events_view(),
        rrb.TextDocumentView(name="Summary", origin="run/summary"),
        rrb.TextDocumentView(name="Run info", origin="run/info"),
    )
    plots = rrb.Tabs(
        rrb.Vertical(*(time_series_view(p, info) for p in paper), name=PAPER_TAB),
        rrb.Vertical(*(time_series_view(p, info) for p in diagnostics), name=DIAGNOSTICS_TAB),
        active_tab=active_tab,
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(arena, docs, row_shares=[2, 1]),
            plots,
            column_shares=[1, 1],
        ),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
        rrb.BlueprintPanel(state="hidden"),
        rrb.SelectionPanel(state="hidden"),
    )


def top_view_eye(info: RunInfo) -> rrb.EyeControls3D:
    """A camera above the target looking straight down (+x right, +y up), framing the desired
    circle and the start position with a margin of about 15 %."""
    g = info.geometry
    hx, hy = (float(v) for v in g["target_xy"])
    extent = float(g["desired_m"])
    robot = info.scenario.get("robot", {})
    if "x_m" in robot and "y_m" in robot:
        extent = max(extent, math.hypot(float(robot["x_m"]) - hx, float(robot["y_m"]) - hy))
    height = 2.0 * extent + 0.25
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(hx, hy, height),
        look_target=(hx, hy, 0.0),
        eye_up=(0.0, 1.0, 0.0),
    )
