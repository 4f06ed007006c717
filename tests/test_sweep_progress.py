"""The progress bar: its line, its rate over this session only, and silence off a terminal."""

from __future__ import annotations

import io

from twin.sweeps.execute import SweepProgress
from twin.sweeps.progress import ProgressBar, format_duration, render


def test_render_counts_rate_and_eta():
    line = render(SweepProgress(done=30, total=100, failed=2, breached=1, elapsed_s=10.0),
                  started_with=10, width=10)
    assert line.startswith("[###-------] 30/100")
    assert "2 failed" in line and "1 breached" in line
    assert "2.00 runs/s" in line  # 20 new runs in 10 s; the 10 resumed ones do not count
    assert line.endswith("ETA 0:35")


def test_format_duration():
    assert format_duration(75.2) == "1:15"
    assert format_duration(3700) == "1:01:40"
    assert format_duration(-3) == "0:00"


def test_bar_is_silent_when_not_a_terminal():
    stream = io.StringIO()
    bar = ProgressBar(stream=stream)
    bar(None, SweepProgress(1, 2, 0, 0, 1.0))
    bar.close()
    assert stream.getvalue() == ""


def test_bar_draws_on_one_line_and_always_draws_the_last_update():
    stream = io.StringIO()
    bar = ProgressBar(stream=stream, enabled=True, max_hz=0.001)
    bar(None, SweepProgress(1, 3, 0, 0, 1.0))
    bar(None, SweepProgress(2, 3, 0, 0, 2.0))  # throttled away
    bar(None, SweepProgress(3, 3, 0, 0, 3.0))  # the last one is always drawn
    bar.close()
    text = stream.getvalue()
    assert text.count("\r") == 2 and " 1/3" in text and " 3/3" in text and " 2/3" not in text
    assert text.endswith("\n")
