"""A picture of a recording as the rerun viewer shows it, taken without a display.

``take_screenshot(rrd, png, at_s=4.0, size=(1280, 720))`` starts this environment's ``rerun``
viewer headless (``--headless --window-size WxH``, rendering on the CPU where there is no GPU,
e.g. Mesa's lavapipe Vulkan driver) on a free local port with the file, waits until the file is
loaded, moves the time cursor through rerun's viewer-control API
(``rerun.experimental.ViewerClient.set_time``, paused), asks the viewer to save the screenshot
(it answers once it has painted the frame), and stops the viewer. About 7 s here, most of it
waiting for the viewer's start-up notices to fade.

The viewer draws with the blueprint stored in the file, the same a person sees on opening it;
``tab="diagnostics"`` draws the same layout opened on the diagnostics tab instead
(``view_blueprint``: rebuilt from the file's run info and the data's extents, as the recorder
built it at close). ``at_s`` may be the run's nominal end (150 for a 150 s run whose last tick is
149.981 s): the cursor then sits on the last tick.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from twin.errors import RecordingError
from twin.recording.rerun_columns import TIMELINE
from twin.recording.target_track import moving_framing, run_target_path
from twin.recording.viewer_process import start_viewer, stop_viewer, viewer_problem, wait_loaded
from twin.units import NS_PER_S

MIN_SIZE_PX = 200
MAX_SIZE_PX = 8192


@dataclass(frozen=True)
class Shot:
    """What was taken: the PNG, the cursor time [s] and the run's last time [s]."""

    path: Path
    at_s: float
    end_s: float


def parse_size(text: str) -> tuple[int, int]:
    """``"1280x720"`` -> (1280, 720); each side an integer in [MIN_SIZE_PX, MAX_SIZE_PX]."""
    parts = text.lower().split("x")
    try:
        width, height = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 1280x720"
                         ) from None
    for side in (width, height):
        if not MIN_SIZE_PX <= side <= MAX_SIZE_PX:
            raise ValueError(f"--size {text!r}: each side must be in [{MIN_SIZE_PX}, "
                             f"{MAX_SIZE_PX}] pixels, got {side}")
    return width, height


def view_blueprint(rrd: str | Path, tab: str, out: str | Path) -> Path:
    """Write to ``out`` (.rbl) the blueprint of run.rrd ``rrd`` opened on plot tab ``tab``
    (one of ``rerun_blueprint.TABS``): the run's panels with the y ranges of its data."""
    import numpy as np

    from twin.recording.readback import read_rrd, rrd_columns, rrd_series
    from twin.recording.rerun_blueprint import TABS, build_blueprint, panel_ranges
    from twin.recording.rerun_panels import panel_extent, run_panels
    from twin.recording.rerun_sink import APPLICATION_ID

    if tab not in TABS:
        raise ValueError(f"--tab {tab!r}: must be one of {', '.join(TABS)}")
    info = recording_info(rrd, read_rrd(rrd).info)
    if info.robots:
        return fleet_view_blueprint(rrd, info, TABS.index(tab), out)
    panels = run_panels(info)
    extents = {}
    for panel in panels:
        _, values = rrd_series(rrd, "/" + panel.entity)
        extent = panel_extent(panel, values) if len(values) else None
        if extent is not None:
            extents[panel.name] = extent
    _, xy = rrd_columns(rrd, "/world/robot", "Transform3D:translation")
    path = np.array([row[0][:2] for row in xy if row], dtype=float)[::5] if xy else None
    target = run_target_path(info)
    if target.moving:  # framed as the recorder framed it (``RerunSink``)
        info, path = moving_framing(info, target, path)
    blueprint = build_blueprint(info, panels, active_tab=TABS.index(tab),
                                y_ranges=panel_ranges(panels, extents), path_xy=path)
    blueprint.save(APPLICATION_ID, str(out))
    return Path(out)


def mcap_layout(mcap: str | Path) -> dict:
    """A layout for run.mcap opened in rerun, in the viewer-control form
    (``ViewerClient.set_blueprint``): the arena seen from above (the points rerun converts from
    the Foxglove point clouds, framed as run.rrd's arena, no grid) beside the events (the
    converted ``foxglove.Log``), the side panels hidden, the time panel collapsed. rerun's own
    layout for an MCAP (a perspective 3D view, a log, every side panel open) is replaced after
    the file has loaded: a blueprint file given beside an MCAP is not applied by rerun 0.41. The
    run's geometry comes from the MCAP's ``run_info`` metadata."""
    import json
    import uuid

    from twin.recording.readback import read_mcap
    from twin.recording.rerun_labels import eye_height

    meta = read_mcap(mcap).metadata.get("run_info", {})
    info = recording_info(mcap, json.loads(meta["json"]) if "json" in meta else None)
    target, seen = run_target_path(info), None
    if target.moving:  # H's whole path and its circles in view
        info, seen = moving_framing(info, target, None)
    hx, hy = (float(v) for v in info.geometry["target_xy"])
    root, arena, events = (str(uuid.uuid4()) for _ in range(3))
    contents = {"ViewContents": {"query": ["+ $origin/**", "- /__properties/**"]}}
    return {
        "/viewport": {"ViewportBlueprint": {"root_container": root}},
        f"/container/{root}": {"ContainerBlueprint": {
            "container_kind": "Horizontal", "contents": [f"/view/{arena}", f"/view/{events}"],
            "col_shares": [3.0, 2.0], "visible": True}},
        f"/view/{arena}": {"ViewBlueprint": {
            "class_identifier": "3D", "display_name": "Arena (top view; run.mcap)",
            "space_origin": "/", "visible": True}},
        f"/view/{arena}/ViewContents": contents,
        f"/view/{arena}/EyeControls3D": {"EyeControls3D": {
            "kind": "Orbital", "position": [hx, hy, eye_height(info, seen)],
            "look_target": [hx, hy, 0.0], "eye_up": [0.0, 1.0, 0.0]}},
        f"/view/{arena}/LineGrid3D": {"LineGrid3D": {"visible": False}},
        f"/view/{events}": {"ViewBlueprint": {
            "class_identifier": "TextLog", "display_name": "Events (run.mcap /events)",
            "space_origin": "/events", "visible": True}},
        f"/view/{events}/ViewContents": contents,
        "/blueprint_panel": {"PanelBlueprint": {"state": "Hidden"}},
        "/selection_panel": {"PanelBlueprint": {"state": "Hidden"}},
        "/time_panel": {"TimePanelBlueprint": {"state": "Collapsed"}},
    }


def fleet_view_blueprint(rrd: str | Path, info, active_tab: int, out: str | Path) -> Path:
    """``view_blueprint`` of a fleet's run.rrd (``rerun_fleet_layout``): y ranges of the data of
    every robot, the arena framing every robot's path, opened on tab ``active_tab``."""
    import numpy as np

    from twin.recording.readback import rrd_columns, rrd_series
    from twin.recording.rerun_fleet import contact_distance, robot_root
    from twin.recording.rerun_fleet_layout import (
        fleet_blueprint,
        fleet_panels,
        fleet_ranges,
        panel_entities,
    )
    from twin.recording.rerun_sink import APPLICATION_ID

    panels = fleet_panels(info)
    extents = {}
    for name, entities in panel_entities(panels, info.robots).items():
        values = [rrd_series(rrd, "/" + e)[1].ravel() for e in entities]
        finite = np.concatenate(values) if values else np.zeros(0)
        finite = finite[np.isfinite(finite)]
        if finite.size:
            extents[name] = (float(finite.min()), float(finite.max()))
    points = []
    for robot in info.robots:
        _, xy = rrd_columns(rrd, f"/{robot_root(robot)}/pose", "Transform3D:translation")
        points += [row[0][:2] for row in xy if row][::5]
    path = np.array(points, dtype=float) if points else None
    blueprint = fleet_blueprint(info, panels, contact_distance(info), fleet_ranges(extents), path,
                                active_tab=active_tab)
    blueprint.save(APPLICATION_ID, str(out))
    return Path(out)


def recording_info(rrd: str | Path, document: dict | None):
    """The ``RunInfo`` a recording was written with, from its ``run/info`` document."""
    from twin.trace.columns import RunInfo

    if not document:
        raise RecordingError(f"{rrd}: no run/info document (not a run.rrd written by twin)")
    fields = {k: document[k] for k in ("name", "seed", "duration_s", "scenario", "geometry",
                                       "recording_id") if k in document}
    robots = tuple(document.get("robots") or ())
    law = {k: tuple(v) for k, v in (document.get("robot_law_columns") or {}).items()}
    return RunInfo(**fields, law_columns=tuple(document.get("law_columns") or ()),
                   robots=robots, robot_law_columns=law)


def cursor_time(at_s: float | None, end_s: float, nominal_end_s: float | None) -> float:
    """The cursor [s] for a requested ``at_s``: the last tick ``end_s`` for None or for any time
    up to the run's nominal end ``nominal_end_s`` past it; ``ValueError`` outside the run."""
    if at_s is None:
        return end_s
    last = max(end_s, nominal_end_s or end_s)
    if not 0.0 <= at_s <= last + 1e-9:
        raise ValueError(f"--at {at_s:g}: outside the recording's time, [0, {last:g}] s")
    return min(float(at_s), end_s)


def take_screenshot(rrd: str | Path, png: str | Path, *, at_s: float | None = None,
                    size: tuple[int, int] = (1280, 720), executable: str | None = None,
                    timeout_s: float = 60.0, settle_s: float = 1.0, notices_s: float = 6.5,
                    blueprint: str | Path | None = None, timeline: str = TIMELINE,
                    nominal_end_s: float | None = None, layout: dict | None = None) -> Shot:
    """Save ``png``: the viewer on ``rrd`` at ``size`` pixels with the cursor at ``at_s``
    (seconds of simulation time; None: the end of the run), at least ``settle_s`` after the
    cursor moved (the plots animate to their bounds) and ``notices_s`` after the viewer started
    (its start-up notices cover the top right corner until then). ``blueprint``: an .rbl
    to show instead of the stored one. ``timeline``: the one to seek (``message_log_time``
    for a run.mcap opened in rerun: its times are the run's nanoseconds after 1970).
    ``nominal_end_s``: the run's duration; an ``at_s`` up to it is taken as its last tick.
    ``layout``: a blueprint in the viewer-control form, set once the file has loaded.
    Raises ``RecordingError`` if the viewer cannot start or render here, ``ValueError`` if
    ``at_s`` lies outside the run."""
    from twin.recording.readback import rerun_executable

    rrd, png = Path(rrd).resolve(), Path(png).resolve()
    exe = executable or rerun_executable()
    if exe is None:
        raise RecordingError("no rerun viewer binary in this environment (pip install rerun-sdk)")
    png.parent.mkdir(parents=True, exist_ok=True)
    files = [rrd, *([Path(blueprint).resolve()] if blueprint else [])]
    with tempfile.TemporaryDirectory() as tmp:
        started = time.monotonic()
        viewer = start_viewer(exe, files, Path(tmp) / "viewer.log", headless=True, size=size)
        try:
            loaded = wait_loaded(viewer, timeline, time.monotonic() + timeout_s)
            client, recording, line = loaded.client, loaded.recording, loaded.timeline
            start_s = (line.start or 0) / NS_PER_S if timeline != TIMELINE else 0.0
            end_s = line.end / NS_PER_S - start_s
            at = cursor_time(at_s, end_s, nominal_end_s)
            cursor = round((at + start_s) * NS_PER_S) / NS_PER_S
            if layout is not None:
                client.set_blueprint(layout, store_id=recording.store_id)
            where = {"timestamp": cursor} if line.time_type == "timestamp" else {"duration": cursor}
            client.set_time(timeline, play_state="paused", recording=recording.store_id, **where)
            # the plots animate to their bounds; the viewer's start-up notices fade after ~6 s
            time.sleep(max(settle_s, started + notices_s - time.monotonic()))
            client.save_screenshot(str(png))
        except RecordingError:
            raise
        except ValueError:
            raise
        except Exception as error:
            raise RecordingError(f"rerun viewer screenshot failed: {error}; "
                                 f"viewer said: {viewer_problem(viewer.log)}") from None
        finally:
            stop_viewer(viewer)
    if not png.exists():
        raise RecordingError(f"{png}: the viewer reported a screenshot but wrote no file")
    return Shot(png, at, end_s)
