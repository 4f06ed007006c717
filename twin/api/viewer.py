"""The rerun viewer inline in a notebook (rerun's notebook widget, ``rerun-notebook``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from twin.errors import RecordingError


def show_recording(rrd: Path, width: int, height: int) -> Any:
    """A notebook viewer of the recording in ``rrd`` (a ``run.rrd``), with the blueprint the
    twin wrote into it; returns the widget (Jupyter displays it)."""
    try:
        import rerun as rr
        from rerun.notebook import Viewer
    except ImportError as error:  # rerun-notebook is the optional "notebook" extra
        raise RecordingError(f"the inline viewer needs rerun's notebook support: pip install "
                             f"'khepera-twin[notebook]' ({error})") from None
    stream = rr.RecordingStream("khepera-twin", recording_id=rrd.parent.name)
    viewer = Viewer(width=width, height=height, recording=stream)
    rr.log_file_from_path(rrd, recording=stream)
    return viewer
