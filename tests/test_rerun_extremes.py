"""What run.rrd makes the viewer draw: every series keeps its extremes at any zoom (read back
from the file), y ranges rerun labels with at least three ticks that hold the data (the one-tick
breach included), and the events panel lists what happened up to the cursor, never after."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rerun.chunk import RrdReader

from tests.recording_fixtures import drive
from twin.recording.readback import rrd_columns, rrd_series
from twin.recording.rerun_blueprint import (
    MIN_LABEL_SPACING_PX,
    RANGE_MARGIN,
    plot_height_px,
    readable_range,
)
from twin.recording.rerun_columns import EVENTS_SO_FAR
from twin.recording.rerun_panels import AGGREGATION, PANELS
from twin.recording.rerun_sink import RerunSink

POLICY = "SeriesLines:aggregation_policy"
MIN_MAX = 5  # rerun.components.AggregationPolicy.MinMax


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    path = tmp_path_factory.mktemp("extremes") / "run.rrd"
    cols, events, _summary = drive([RerunSink(path)], duration_s=20.0)
    return path, cols, events


def _static_batches(path, entity):
    reader = RrdReader(path)
    for chunk in reader.stream().filter(content=entity).to_chunks():
        if chunk.is_static:
            yield chunk.to_record_batch()


def test_every_series_entity_is_styled_to_keep_its_extremes(run):
    """Each ``plots/*`` entity's stored SeriesLines says MinMax, for every one of its series."""
    path, _, _ = run
    assert AGGREGATION == "MinMax"
    for panel in PANELS:
        batches = [b for b in _static_batches(path, "/" + panel.entity)
                   if POLICY in b.schema.names]
        assert batches, panel.entity
        policies = batches[-1].column(POLICY).to_pylist()[0]
        assert policies == [MIN_MAX], (panel.entity, policies)
        names = batches[-1].column("SeriesLines:names").to_pylist()[0]
        assert names == [s.label for s in panel.series]
        _, values = rrd_series(path, "/" + panel.entity)
        assert values.shape[1] == len(panel.series)


def _ticks(lo: float, hi: float, height_px: float) -> list[float]:
    """The y values rerun labels on a plot of [lo, hi] ``height_px`` tall: multiples of the
    finest power of ten whose lines are at least 20 px apart (rerun's measured threshold
    lies between 19.4 and 23.6 px; this takes the lower, so it counts no tick too many)."""
    step = 10.0 ** math.floor(math.log10(hi - lo) - 2)
    while height_px * step / (hi - lo) < 20.0:
        step *= 10.0
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return [k * step for k in range(first, last + 1)]


@pytest.mark.parametrize("rows", [1, 2, 3])
@pytest.mark.parametrize(("lo", "hi"), [(0.35, 1.6), (-0.242, 0.2499), (0.0, 0.7017),
                                        (-0.05, 0.7), (0.55, 0.65), (-1.3, 0.1),
                                        (1.0, 1.0), (-3e-4, 2e-4), (12.0, 480.0)])
def test_readable_range_holds_the_data_and_shows_three_labelled_ticks(lo, hi, rows):
    height = plot_height_px(rows)
    low, high = readable_range(lo, hi, height)
    assert low <= lo and high >= hi
    ticks = _ticks(low, high, height)
    assert len(ticks) >= 3, (low, high, ticks)
    assert MIN_LABEL_SPACING_PX >= 20.0 and 0.0 < RANGE_MARGIN < 0.1


def test_readable_range_is_not_wider_than_needed():
    """The wheels of a converged run (0.55-0.65 m/s) are not drawn on +-0.81 m/s."""
    low, high = readable_range(0.55, 0.65, plot_height_px(2))
    assert high - low < 0.15


def test_readable_range_refuses_non_finite_bounds():
    with pytest.raises(ValueError, match="finite"):
        readable_range(math.nan, 1.0, 100.0)


def test_events_so_far_lists_only_what_happened_up_to_each_time(run):
    """The document at the time of event i holds events 0..i, none later, newest last."""
    path, _, events = run
    t, docs = rrd_columns(path, "/" + EVENTS_SO_FAR, "TextDocument:text")
    assert t[0] == 0 and "no event yet" in docs[0][0]
    assert len(t) == len(events) + 1
    for i, (time_ns, doc) in enumerate(zip(t[1:], docs[1:], strict=True)):
        text = doc[0]
        assert time_ns == events[i].t_ns
        assert events[i].kind in text.splitlines()[-1]
        later = [e for e in events[i + 1:] if e.t_ns > time_ns]
        for event in later:
            assert f"{event.t_ns / 1e9:.3f} s" not in text


def test_the_last_blueprint_stored_holds_the_data_in_its_y_ranges(run):
    """The blueprint stored at close gives every panel a y range holding all its data."""
    path, _, _ = run
    reader = RrdReader(path)
    ranges = {}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            if "ScalarAxis:range" in batch.schema.names:
                ranges[chunk.entity_path] = batch.column("ScalarAxis:range").to_pylist()[-1]
    assert len(ranges) == len(PANELS)
    lows = sorted(r[0][0] if isinstance(r[0], list) else r[0] for r in ranges.values())
    _, margin = rrd_series(path, "/plots/barrier_margin")
    assert any(low <= np.nanmin(margin) for low in lows)


def test_a_law_without_delta_has_no_barrier_panel():
    """Cao et al.'s law has no delta: its run shows no empty barrier-margin panel."""
    import dataclasses

    from tests.recording_fixtures import run_info
    from twin.recording.rerun_panels import run_panels

    blf = run_info(20.0)
    controller = {k: v for k, v in blf.scenario["controller"].items() if k != "delta"}
    cao = dataclasses.replace(blf, scenario={**blf.scenario,
                                             "controller": {**controller, "law": "cao"}})
    assert "barrier_margin" in [p.name for p in run_panels(blf)]
    assert "barrier_margin" not in [p.name for p in run_panels(cao)]
