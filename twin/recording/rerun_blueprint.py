"""The stored blueprint of run.rrd: what the viewer shows when it opens the file.

Left: the arena seen from above (top 2/3) over the events so far (the events up to the time
cursor), with every event, the summary and the run info as tabs. Right: two tabs: the paper's
three panels (range, bearing, turn rate), each about a third of the window's height, and the
diagnostics (range rate, wheels, eta, barrier margin and the law's own columns) in a grid of two
columns, so each is as tall as the window allows. Every time-series view shows the whole run, 0
to ``duration_s``, whatever the time cursor (``time_axis_range``); the arena accumulates the
trail from the start to the cursor. Time, blueprint and selection panels start collapsed or
hidden to give the views room.

y ranges: rerun labels the y axis only at powers of ten whose grid lines are at least about 20
px apart (measured: 19 px unlabelled, 24 px labelled), so an automatic range such as 0.35-1.6 m
on a 160 px plot shows the one label "1". ``readable_range`` widens a panel's data range to whole
grid steps so that at least three labelled ticks show at 1280x720 (``plot_height_px``); the
sink stores the blueprint again at close with the ranges of the data it sent
(``RerunSink.close``). The x axis is rerun's: it labels a duration timeline at ticks at least
150 px apart and writes a whole minute as "+1m" (one minute, not a metre), which rerun 0.41
offers no setting to change; the tab names say so.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import rerun.blueprint as rrb

from twin.recording.rerun_columns import EVENTS_SO_FAR, TIMELINE
from twin.recording.rerun_labels import eye_height
from twin.recording.rerun_panels import Panel, run_panels
from twin.trace.columns import RunInfo

PAPER_TAB = "Paper: r, θ, Ω  (time: +1m = 60 s)"
DIAGNOSTICS_TAB = "Diagnostics"
TABS = ("paper", "diagnostics")
"""The names of the plot tabs, in order (``build_blueprint``'s ``active_tab`` indexes them)."""

RIGHT_COLUMN_PX = 628.0
"""Height of the plots' tab at a 1280x720 window [px] (720 less the top bar, the collapsed time
panel and the tab bar), as measured on screenshots."""
VIEW_CHROME_PX = 52.0
"""Height of a time-series view that is not plot: its title bar and the x-axis labels [px]."""
MIN_LABEL_SPACING_PX = 22.0
"""Least distance between grid lines that rerun labels, with a margin [px] (``readable_range``;
measured: lines 19.4 px apart unlabelled, 23.6 px labelled)."""
RANGE_MARGIN = 0.03
"""Padding of a y range beyond its outer ticks, a fraction of the range (no label cut in half)."""


def plot_height_px(rows: int) -> float:
    """Height of each plot [px] at 1280x720 when ``rows`` views share the tab's height."""
    return RIGHT_COLUMN_PX / max(rows, 1) - VIEW_CHROME_PX


def readable_range(lo: float, hi: float, height_px: float,
                   min_spacing_px: float = MIN_LABEL_SPACING_PX) -> tuple[float, float]:
    """A y range [lo', hi'] holding [lo, hi] on which rerun labels at least three ticks.

    rerun's grid lines lie at multiples of powers of ten, labelled where they are at least
    ``min_spacing_px`` apart. The step is the finest power of ten ``s`` for which the range
    widened outward to multiples of ``s`` (and to at least two steps) still leaves that much
    room per step on a plot ``height_px`` tall; the result is padded by ``RANGE_MARGIN``.
    A zero-width range is first widened to +-0.5 of a unit (or 5 % of its value).
    """
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"readable_range({lo!r}, {hi!r}): bounds must be finite")
    lo, hi = min(lo, hi), max(lo, hi)
    if hi - lo < 1e-12:
        half = 0.05 * abs(lo) if lo != 0.0 else 0.5
        lo, hi = lo - half, hi + half
    step = 10.0 ** math.floor(math.log10(hi - lo) - 1.0)
    while True:
        start = math.floor(lo / step + 1e-9) * step
        stop = math.ceil(hi / step - 1e-9) * step
        steps = max(round((stop - start) / step), 2)
        stop = start + steps * step
        if height_px / (steps * (1.0 + 2.0 * RANGE_MARGIN)) >= min_spacing_px:
            pad = RANGE_MARGIN * (stop - start)
            return start - pad, stop + pad
        step *= 10.0


def view_title(panel: Panel, info: RunInfo) -> str:
    """The panel's view name with the run's numbers filled in (e.g. the wheel limit)."""
    return panel.view_name.format(**{k: v for k, v in info.geometry.items()
                                     if isinstance(v, (int, float))})


def time_axis_range(info: RunInfo) -> tuple[float, float]:
    """The default x range of every time-series view: the whole run [s]."""
    return 0.0, float(info.duration_s)


def time_series_view(panel: Panel, info: RunInfo,
                     y_range: tuple[float, float] | None = None) -> rrb.TimeSeriesView:
    """One panel over the whole run, all its data visible, no legend box over the curves;
    ``y_range``: the y axis (None: rerun fits it to the data)."""
    start, end = time_axis_range(info)
    return rrb.TimeSeriesView(
        name=view_title(panel, info),
        origin=panel.entity,
        axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range, zoom_lock=False),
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
    """The table of every event: level, then the text (which starts with the time, see
    ``rerun_scene.event_text``); no entity column, no time column (too narrow to read)."""
    return rrb.TextLogView(
        name="All events",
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


def panel_ranges(panels: Sequence[Panel],
                 extents: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """The y range of each panel with data: its extent (``rerun_panels.panel_extent``) made
    readable (``readable_range``) for the height the panel gets in its tab."""
    paper, diagnostics = split_panels(panels)
    rows = {p.name: len(paper) for p in paper}
    rows.update({p.name: math.ceil(len(diagnostics) / 2) for p in diagnostics})
    return {p.name: readable_range(*extents[p.name], plot_height_px(rows[p.name]))
            for p in panels if p.name in extents}


def split_panels(panels: Sequence[Panel]) -> tuple[list[Panel], list[Panel]]:
    """(the paper's panels, the diagnostics panels)."""
    paper = [p for p in panels if p.name in ("range", "bearing", "turn_rate")]
    return paper, [p for p in panels if p not in paper]


def build_blueprint(info: RunInfo, panels: Sequence[Panel] | None = None,
                    active_tab: int = 0,
                    y_ranges: Mapping[str, tuple[float, float]] | None = None,
                    path_xy: np.ndarray | None = None) -> rrb.Blueprint:
    """The layout described in the module docstring, for this run's panels; ``active_tab``
    0 opens on the paper's panels, 1 on the diagnostics; ``y_ranges``: the y axis of each
    panel by name (``panel_ranges``; a panel not named there is fitted by rerun); ``path_xy``:
    the robot's path [m], which the arena then frames whole."""
    panels = run_panels(info) if panels is None else tuple(panels)
    ranges = dict(y_ranges or {})
    paper, diagnostics = split_panels(panels)
    arena = rrb.Spatial3DView(
        name="Arena (top view)",
        origin="world",
        eye_controls=top_view_eye(info, path_xy),
        line_grid=rrb.LineGrid3D(visible=False),
        time_ranges=rrb.VisibleTimeRange(
            TIMELINE,
            start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        ),
    )
    docs = rrb.Tabs(
        rrb.TextDocumentView(name="Events so far", origin=EVENTS_SO_FAR),
        events_view(),
        rrb.TextDocumentView(name="Summary", origin="run/summary"),
        rrb.TextDocumentView(name="Run info", origin="run/info"),
    )
    plots = rrb.Tabs(
        rrb.Vertical(*(time_series_view(p, info, ranges.get(p.name)) for p in paper),
                     name=PAPER_TAB),
        rrb.Grid(*(time_series_view(p, info, ranges.get(p.name)) for p in diagnostics),
                 grid_columns=2, name=DIAGNOSTICS_TAB),
        active_tab=active_tab,
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(arena, docs, row_shares=[2, 1]),
            plots,
            column_shares=[9, 11],
        ),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
        rrb.BlueprintPanel(state="hidden"),
        rrb.SelectionPanel(state="hidden"),
    )


def top_view_eye(info: RunInfo, path_xy: np.ndarray | None = None) -> rrb.EyeControls3D:
    """A camera above the target looking straight down (+x right, +y up), framing the desired
    circle and the start position with a margin of about 15 %, and the whole path ``path_xy``
    when given (``rerun_scene.eye_height``)."""
    hx, hy = (float(v) for v in info.geometry["target_xy"])
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(hx, hy, eye_height(info, path_xy)),
        look_target=(hx, hy, 0.0),
        eye_up=(0.0, 1.0, 0.0),
    )
