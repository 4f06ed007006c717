"""This environment's rerun viewer as a child process, driven through rerun's viewer-control API.

``start_viewer(path)`` starts ``rerun`` on a recording (a run.rrd or a run.mcap) listening on a
free local port, in its own session (the ``rerun`` launcher starts the binary as a child);
``wait_loaded`` connects a ``rerun.experimental.ViewerClient`` and returns once the viewer has
loaded the file's timeline; ``stop_viewer`` ends both processes. ``take_screenshot`` runs a headless
viewer this way; ``open_with_layout`` leaves a desktop viewer running with a layout set.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.errors import RecordingError


@dataclass(frozen=True)
class ViewerProcess:
    """A started viewer: its process, the control URL and the file its output goes to."""

    process: subprocess.Popen
    url: str
    log: Path


@dataclass(frozen=True)
class LoadedRecording:
    """A viewer that has loaded a recording: the viewer, the control client, the recording's
    state entry and the timeline's state entry (``start``, ``end`` [ns], ``time_type``)."""

    viewer: ViewerProcess
    client: Any
    recording: Any
    timeline: Any


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_viewer(exe: str, files: list[Path], log: Path, *, headless: bool = False,
                 size: tuple[int, int] | None = None) -> ViewerProcess:
    """Start the viewer ``exe`` on ``files`` (a recording, optionally a blueprint .rbl) on a
    free port; its output goes to ``log``. ``size``: the window in pixels (headless: required)."""
    port = free_port()
    args = [exe, "--port", str(port), "--hide-welcome-screen", "--memory-limit", "2GB"]
    if headless:
        args.append("--headless")
    if size is not None:
        args += ["--window-size", f"{size[0]}x{size[1]}"]
    with log.open("wb") as sink:
        process = subprocess.Popen(
            [*args, *(str(f) for f in files)],
            stdin=subprocess.DEVNULL, stdout=sink, stderr=sink, start_new_session=True,
        )
    return ViewerProcess(process, f"rerun+http://127.0.0.1:{port}/proxy", log)


def viewer_problem(log: Path) -> str:
    """The viewer's last error line (or its last output), with a hint where it is the GPU."""
    text = log.read_text(errors="replace") if log.exists() else ""
    lines = [ln for ln in text.splitlines() if "panicked" in ln or "ERROR" in ln]
    problem = (lines[-1] if lines else text.strip()[-300:]) or "no output"
    if any(s in problem for s in ("render context", "graphics adapter", "render state")):
        problem += (" (no usable GPU here: the headless viewer needs a Vulkan driver, e.g. "
                    "Mesa's software lavapipe, Debian package mesa-vulkan-drivers)")
    return problem


def wait_loaded(viewer: ViewerProcess, timeline: str, deadline: float) -> LoadedRecording:
    """The viewer once it listens and has loaded ``timeline`` (``time.monotonic`` ``deadline``);
    ``RecordingError`` if it exits or the deadline passes first."""
    from rerun.experimental import ViewerClient

    client = None
    while time.monotonic() < deadline:
        if viewer.process.poll() is not None:
            raise RecordingError(f"rerun viewer exited ({viewer.process.returncode}) before "
                                 f"the recording loaded: {viewer_problem(viewer.log)}")
        with contextlib.suppress(Exception):  # not listening yet, or still loading
            client = client or ViewerClient.connect(viewer.url)
            state = client.get_state()
            for recording in state.recordings:
                for line in recording.timelines:
                    if line.name == timeline and line.end is not None and not state.loading:
                        return LoadedRecording(viewer, client, recording, line)
        time.sleep(0.1)  # polling another process: the viewer has no "loaded" notification
    raise RecordingError("rerun viewer did not load the recording in time: "
                         f"{viewer_problem(viewer.log)}")


def stop_viewer(viewer: ViewerProcess) -> None:
    """End the viewer and its children (both are in the session started for them)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(viewer.process.pid, sig)
        try:
            viewer.process.wait(timeout=5)
            return
        except subprocess.TimeoutExpired:
            continue


def open_with_layout(exe: str, path: Path, log: Path, *, timeline: str, layout: dict,
                     timeout_s: float = 30.0, headless: bool = False,
                     size: tuple[int, int] | None = None) -> LoadedRecording:
    """A viewer on ``path`` left running with ``layout`` (a blueprint in the viewer-control form,
    ``ViewerClient.set_blueprint``) set once the file has loaded: rerun 0.41 applies no
    blueprint file given beside an MCAP. The viewer is stopped if it cannot load the file."""
    viewer = start_viewer(exe, [path], log, headless=headless, size=size)
    try:
        loaded = wait_loaded(viewer, timeline, time.monotonic() + timeout_s)
        loaded.client.set_blueprint(layout, store_id=loaded.recording.store_id)
    except BaseException:
        stop_viewer(viewer)
        raise
    return loaded
