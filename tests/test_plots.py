"""plot_run: the PNG figures exist, are real images with the circles' colours, and need inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w
from matplotlib.image import imread

from tests.recording_fixtures import SCENARIO, distinct_colours, drive
from twin.errors import RecordingError
from twin.recording import DESIRED_RGB, ROBOT_RGB, SAFETY_RGB
from twin.recording.csv_sink import CsvSink
from twin.recording.plots import FIGURE_NAMES, _pi_formatter, plot_run


def make_run_dir(path, duration_s=30.0, status="ok"):
    path.mkdir(parents=True, exist_ok=True)
    (path / "scenario.toml").write_text(tomli_w.dumps(dict(SCENARIO, duration_s=duration_s)))
    fail = 0.6 * duration_s if status == "error" else None
    _, _, summary = drive([CsvSink(path / "trace.csv")], duration_s, fail_at_s=fail)
    (path / "summary.json").write_text(json.dumps(summary))
    return path


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    run_dir = make_run_dir(tmp_path_factory.mktemp("plots") / "run")
    return run_dir, plot_run(run_dir)


def has_colour(image, rgb, tol=0.08, min_pixels=50):
    target = np.array(rgb) / 255
    close = np.all(np.abs(image[..., :3] - target) < tol, axis=-1)
    return int(close.sum()) >= min_pixels


def test_writes_the_three_figures_next_to_the_recordings(figures):
    run_dir, paths = figures
    assert [p.name for p in paths] == list(FIGURE_NAMES)
    assert all(p.parent == run_dir and p.stat().st_size > 20_000 for p in paths)


def test_figures_are_not_blank(figures):
    for path in figures[1]:
        image = imread(path)
        assert image.shape[0] > 500 and image.shape[1] > 800
        assert image[..., :3].std() > 0.05, path.name
        assert distinct_colours(image) > 200, path.name


def test_trajectory_draws_the_circles_and_the_path(figures):
    image = imread(figures[1][0])
    for rgb in (DESIRED_RGB, SAFETY_RGB, ROBOT_RGB):
        assert has_colour(image, rgb), rgb


def test_an_error_run_still_plots_what_it_has(tmp_path):
    run_dir = make_run_dir(tmp_path / "failed", duration_s=10.0, status="error")
    assert len(plot_run(run_dir)) == 3


def test_missing_trace_names_the_file(tmp_path):
    (tmp_path / "scenario.toml").write_text(tomli_w.dumps(SCENARIO))
    with pytest.raises(RecordingError, match="trace.csv"):
        plot_run(tmp_path)


def test_pi_tick_labels():
    assert [_pi_formatter(v * np.pi / 4, 0) for v in range(5)] == ["0", "π/4", "π/2", "3π/4", "π"]


def test_twin_plot_prints_the_figures(figures, capsys):
    from twin.cli import main

    run_dir, _ = figures
    assert main(["plot", str(run_dir)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(run_dir / name) for name in FIGURE_NAMES]


def test_twin_plot_refuses_a_missing_folder(tmp_path, capsys):
    from twin.cli import main

    assert main(["plot", str(tmp_path / "nope")]) == 2
    assert "not a run folder" in capsys.readouterr().err
