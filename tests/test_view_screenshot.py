"""``twin view RUN_DIR --screenshot PNG --at T``: a real picture from the headless rerun viewer."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from tests.recording_fixtures import distinct_colours, drive
from twin.recording.readback import rerun_executable
from twin.recording.rerun_sink import RerunSink
from twin.recording.screenshot import parse_size

NO_RENDERER = ("No graphics adapter", "Failed to get render context", "Failed to create render")


def twin(*args: str, **kw) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return subprocess.run([sys.executable, "-m", "twin.cli", *args], capture_output=True,
                          text=True, env=env, check=False, timeout=120, **kw)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("view")
    drive([RerunSink(folder / "run.rrd")], duration_s=12.0)
    return folder


def test_screenshot_at_4_s_is_a_real_picture_of_the_requested_size(run_dir, tmp_path):
    if rerun_executable() is None:
        pytest.skip("no rerun viewer binary")
    png = tmp_path / "out.png"
    done = twin("view", str(run_dir), "--screenshot", str(png), "--at", "4", "--size", "960x540")
    if done.returncode != 0 and any(s in done.stderr for s in NO_RENDERER):
        pytest.skip(f"the rerun viewer cannot render here: {done.stderr.strip()[-200:]}")
    assert done.returncode == 0, done.stderr
    assert "at t = 4.000 s" in done.stdout
    image = imread(png)
    assert image.shape[:2] == (540, 960)
    rgb = (image[..., :3] * 255).round().astype(np.uint8).reshape(-1, 3)
    assert distinct_colours(rgb) > 500  # text, curves, circles: not a blank or single-colour
    assert rgb.std(axis=0).max() > 10


def test_bad_screenshot_options_are_refused_before_any_viewer_starts(run_dir, tmp_path):
    png = tmp_path / "never.png"
    done = twin("view", str(run_dir), "--screenshot", str(png), "--at", "-1")
    assert done.returncode == 2 and "--at -1" in done.stderr
    done = twin("view", str(run_dir), "--screenshot", str(png), "--size", "big")
    assert done.returncode == 2 and "--size 'big'" in done.stderr
    done = twin("view", str(run_dir), "--at", "4")
    assert done.returncode == 2 and "--at needs --screenshot" in done.stderr
    assert not png.exists()


def test_sizes_parse_and_are_bounded():
    assert parse_size("1920x1080") == (1920, 1080)
    for bad in ("1920", "0x100", "1920x1080x3", "axb", "100000x100"):
        with pytest.raises(ValueError, match="--size"):
            parse_size(bad)


def test_help_documents_the_screenshot():
    done = twin("view", "--help")
    assert "--screenshot PNG" in done.stdout and "--at T_S" in done.stdout
    assert "--size WxH" in done.stdout


def test_the_run_s_nominal_end_is_its_last_tick():
    from twin.recording.screenshot import cursor_time

    assert cursor_time(150.0, 149.981, 150.0) == 149.981   # --at 150 for a 150 s run
    assert cursor_time(None, 149.981, 150.0) == 149.981
    assert cursor_time(4.0, 149.981, 150.0) == 4.0
    with pytest.raises(ValueError, match="--at 150.5"):
        cursor_time(150.5, 149.981, 150.0)
    with pytest.raises(ValueError, match="--at 150"):
        cursor_time(150.0, 149.981, None)  # no duration known: the last tick is the end


def test_tab_choices_are_the_blueprint_s_tabs():
    from twin.cli.view import TAB_CHOICES
    from twin.recording.rerun_blueprint import TABS

    assert TAB_CHOICES == TABS


def test_a_run_mcap_is_a_recording_to_open(run_dir, tmp_path):
    from twin.cli.view import recording_path

    mcap = tmp_path / "run.mcap"
    mcap.write_bytes(b"\x89MCAP0\r\n")
    assert recording_path(mcap) == mcap
    assert recording_path(tmp_path) == mcap          # a folder with only a run.mcap
    assert recording_path(run_dir) == run_dir / "run.rrd"
    assert recording_path(tmp_path / "nothing") is None
    done = twin("view", str(mcap), "--screenshot", str(tmp_path / "x.png"), "--tab", "paper")
    assert done.returncode == 2 and "only a run.rrd has the plot tabs" in done.stderr
    done = twin("view", str(run_dir), "--tab", "diagnostics")
    assert done.returncode == 2 and "--tab needs --screenshot" in done.stderr


def test_the_diagnostics_tab_is_pictured_at_the_run_s_nominal_end(run_dir, tmp_path):
    """``--tab diagnostics --at 12`` on a 12 s run (last tick 11.98 s): a real picture, and a
    different one from the paper tab's."""
    if rerun_executable() is None:
        pytest.skip("no rerun viewer binary")
    shots = {}
    for tab in ("paper", "diagnostics"):
        png = tmp_path / f"{tab}.png"
        done = twin("view", str(run_dir), "--screenshot", str(png), "--at", "12", "--tab", tab,
                    "--size", "960x540")
        if done.returncode != 0 and any(s in done.stderr for s in NO_RENDERER):
            pytest.skip(f"the rerun viewer cannot render here: {done.stderr.strip()[-200:]}")
        assert done.returncode == 0, done.stderr
        assert "at t = 11.980 s of 11.980 s" in done.stdout and f"tab {tab}" in done.stdout
        shots[tab] = imread(png)[..., :3]
    right = slice(shots["paper"].shape[1] // 2, None)  # the plots' half differs
    assert np.abs(shots["paper"][:, right] - shots["diagnostics"][:, right]).mean() > 0.01


def test_the_mcap_layout_is_a_top_view_beside_the_events(tmp_path):
    """The layout set on a run.mcap in rerun: a container holding a 3D view looking straight
    down on H from above and a text log of /events; the side panels hidden."""
    from tests.recording_fixtures import drive
    from twin.recording.mcap_sink import McapSink
    from twin.recording.screenshot import mcap_layout

    drive([McapSink(tmp_path / "run.mcap")], duration_s=4.0)
    layout = mcap_layout(tmp_path / "run.mcap")
    root = layout["/viewport"]["ViewportBlueprint"]["root_container"]
    container = layout[f"/container/{root}"]["ContainerBlueprint"]
    kinds = [layout[v]["ViewBlueprint"]["class_identifier"] for v in container["contents"]]
    assert kinds == ["3D", "TextLog"]
    arena, events = container["contents"]
    assert layout[events]["ViewBlueprint"]["space_origin"] == "/events"
    eye = layout[f"{arena}/EyeControls3D"]["EyeControls3D"]
    assert eye["look_target"] == [0.0, 0.0, 0.0] and eye["position"][2] > 2.0
    assert eye["position"][:2] == [0.0, 0.0]
    for panel in ("/blueprint_panel", "/selection_panel"):
        assert layout[panel]["PanelBlueprint"]["state"] == "Hidden"


def test_a_viewer_opened_on_run_mcap_shows_the_twins_layout(tmp_path):
    """``twin view RUN/run.mcap`` on a display: the viewer left running has the top view and the
    events set (read back from the viewer), not rerun's own MCAP layout."""
    from tests.recording_fixtures import drive
    from twin.cli.view import MCAP_TIMELINE
    from twin.errors import RecordingError
    from twin.recording.mcap_sink import McapSink
    from twin.recording.screenshot import mcap_layout
    from twin.recording.viewer_process import open_with_layout, stop_viewer

    exe = rerun_executable()
    if exe is None:
        pytest.skip("no rerun viewer binary")
    mcap = tmp_path / "run.mcap"
    drive([McapSink(mcap)], duration_s=4.0)
    try:
        loaded = open_with_layout(exe, mcap, tmp_path / "viewer.log", timeline=MCAP_TIMELINE,
                                  layout=mcap_layout(mcap), headless=True, size=(960, 540))
    except RecordingError as error:
        if any(s in str(error) for s in NO_RENDERER):
            pytest.skip(f"the rerun viewer cannot render here: {error}")
        raise
    try:
        blueprint = loaded.client.get_blueprint(store_id=loaded.recording.store_id)
        assert loaded.viewer.process.poll() is None  # left running for the user
    finally:
        stop_viewer(loaded.viewer)
    text = repr(blueprint)
    assert "Arena (top view; run.mcap)" in text and "Events (run.mcap /events)" in text
