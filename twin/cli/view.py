"""``twin view RUN_DIR``: open the run's recording in the rerun viewer, or say how to, or take
a picture of it.

With a display (macOS, Windows, or ``DISPLAY`` / ``WAYLAND_DISPLAY`` set) the ``rerun`` viewer
of this environment is started in the background on ``run.rrd``. Without one (a server, CI,
SSH without X forwarding), or with ``--print``, it prints the commands to run elsewhere.
``--screenshot PNG [--tab paper|diagnostics] [--at T_S] [--size WxH]`` needs no display: the
viewer runs headless, the time cursor is set to ``T_S`` and the picture saved
(``recording.screenshot``). ``RUN_DIR/run.mcap`` (or a run folder that has only a run.mcap) is
opened the same way: rerun reads MCAP and converts its Foxglove messages (the frame tree, the
scene, the log) into its own views. Its picture uses the top view beside the events
(``recording.screenshot.mcap_layout``), and so does a viewer opened on a display: rerun 0.41
applies no blueprint file given beside an MCAP, so the layout is set through the viewer-control
API once the file has loaded (``recording.viewer_process.open_with_layout``).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

from twin.cli import COMMAND_HELP, EXIT_FAILED, EXIT_INVALID, EXIT_OK


def rerun_version() -> str:
    """The installed rerun-sdk version (the one that wrote run.rrd)."""
    try:
        return importlib.metadata.version("rerun-sdk")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("view", help=COMMAND_HELP["view"])
    parser.add_argument("run_dir", type=Path,
                        help="run folder, or its run.rrd or run.mcap (any .rrd / .mcap file)")
    parser.add_argument("--print", dest="print_only", action="store_true",
                        help="only print the commands, do not start a viewer")
    parser.add_argument("--screenshot", type=Path, metavar="PNG",
                        help="save a picture of the recording as the viewer shows it, with "
                             "no display needed (headless viewer, software rendering if no GPU)")
    parser.add_argument("--at", type=float, metavar="T_S",
                        help="with --screenshot: the time cursor, seconds of simulation time "
                             "(default, or any time up to the run's duration_s: its last tick)")
    parser.add_argument("--tab", choices=TAB_CHOICES, default=None,
                        help="with --screenshot of a run.rrd: the plot tab shown (default "
                             "paper, the tab the recording opens on)")
    parser.add_argument("--size", default="1280x720", metavar="WxH",
                        help="with --screenshot: the window size in pixels (default 1280x720)")
    parser.set_defaults(func=run)


def has_display(environ: Mapping[str, str] = os.environ, platform: str = sys.platform) -> bool:
    """Whether a desktop viewer window can be shown here."""
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


TAB_CHOICES = ("paper", "diagnostics")
"""``--tab`` values (``recording.rerun_blueprint.TABS``; a test checks they agree)."""


def recording_path(target: Path) -> Path | None:
    """The recording to open: ``target`` itself if it is a .rrd or .mcap file, else the run
    folder's run.rrd, else its run.mcap; None if there is none."""
    from twin.recording.readback import MCAP_NAME, RRD_NAME

    if target.is_file() and target.suffix in (".rrd", ".mcap"):
        return target
    for name in (RRD_NAME, MCAP_NAME):
        path = target / name
        if path.is_file():
            return path
    return None


def instructions(rrd: Path, reason: str) -> str:
    from twin.recording.readback import MCAP_NAME

    mcap = rrd.with_name(MCAP_NAME)
    if rrd.suffix == ".mcap":
        return "\n".join([
            f"{reason}. To look at this run's MCAP:",
            f"  rerun (rerun-sdk=={rerun_version()}) reads it directly:  rerun {rrd}",
            "  or open it in Foxglove (3D, Plot, Log panels; the frame tree world -> robot)",
            f"  or take a picture here:  twin view {rrd} --screenshot view.png",
        ])
    lines = [
        f"{reason}. To look at this run:",
        f"  on a machine with a display (rerun-sdk=={rerun_version()}, the version that wrote it):",
        f"      rerun {rrd}",
        "  or serve a web viewer from here, then browse http://127.0.0.1:9090 (over SSH:",
        "  ssh -L 9090:localhost:9090 -L 9876:localhost:9876 <this host>):",
        f"      rerun --serve-web {rrd}",
        "  check the file without a viewer:",
        f"      rerun rrd verify {rrd}        (twin inspect {rrd.parent} for a summary)",
        "  or take a picture here, no display needed:",
        f"      twin view {rrd.parent} --screenshot view.png --at 4 [--tab diagnostics] "
        "[--size 1920x1080]",
    ]
    if mcap.exists():
        lines.append(f"  the same run for Foxglove: open {mcap} in Foxglove (3D, Plot, Log panels)")
    return "\n".join(lines)


MCAP_TIMELINE = "message_log_time"
"""The timeline rerun gives an MCAP file: each message's log time (the run's nanoseconds)."""


def screenshot(rrd: Path, args: argparse.Namespace) -> int:
    """``--screenshot``: the picture, or a one-line error (2: bad option, 1: viewer failed)."""
    import tempfile

    from twin.errors import RecordingError
    from twin.recording.readback import read_rrd
    from twin.recording.screenshot import (
        mcap_layout,
        parse_size,
        take_screenshot,
        view_blueprint,
    )

    try:
        size = parse_size(args.size)
        if args.at is not None and not args.at >= 0.0:
            raise ValueError(f"--at {args.at:g}: must be a time >= 0 s")
        if args.tab is not None and rrd.suffix == ".mcap":
            raise ValueError(f"--tab {args.tab}: only a run.rrd has the plot tabs (got {rrd})")
    except ValueError as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_INVALID
    try:
        with tempfile.TemporaryDirectory() as tmp:
            options: dict = {"at_s": args.at, "size": size}
            if rrd.suffix == ".mcap":
                options["timeline"] = MCAP_TIMELINE
                options["layout"] = mcap_layout(rrd)
            else:
                info = read_rrd(rrd).info or {}
                options["nominal_end_s"] = info.get("duration_s")
                if args.tab not in (None, "paper"):
                    options["blueprint"] = view_blueprint(rrd, args.tab, Path(tmp) / "view.rbl")
            shot = take_screenshot(rrd, args.screenshot, **options)
    except ValueError as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_INVALID
    except RecordingError as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_FAILED
    tab = f", tab {args.tab}" if args.tab else ""
    print(f"wrote {shot.path} ({size[0]}x{size[1]}, {rrd} at t = {shot.at_s:.3f} s "
          f"of {shot.end_s:.3f} s{tab})")
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    from twin.recording.readback import RRD_NAME, rerun_executable

    rrd = recording_path(args.run_dir)
    if rrd is None:
        print(f"twin: error: {args.run_dir}: no {RRD_NAME} or run.mcap here (a run folder "
              "written by `twin run` without --no-record, or a .rrd / .mcap file)",
              file=sys.stderr)
        return EXIT_INVALID
    if args.screenshot is not None:
        return screenshot(rrd, args)
    for name in ("at", "tab"):
        if getattr(args, name) is not None:
            print(f"twin: error: --{name} needs --screenshot PNG", file=sys.stderr)
            return EXIT_INVALID
    exe = rerun_executable()
    if args.print_only:
        print(instructions(rrd, "Not starting a viewer (--print)"))
    elif exe is None:
        print(instructions(rrd, "No rerun viewer binary found in this environment"))
    elif not has_display():
        print(instructions(rrd, "No display here (DISPLAY and WAYLAND_DISPLAY are unset)"))
    elif rrd.suffix == ".mcap":
        return open_mcap(exe, rrd)
    else:
        process = subprocess.Popen(
            [exe, str(rrd)], start_new_session=True,
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        print(f"opened {rrd} in the rerun viewer (pid {process.pid})")
    return EXIT_OK


def open_mcap(exe: str, mcap: Path, *, headless: bool = False) -> int:
    """A desktop viewer on ``mcap`` with the twin's layout (the top view beside the events),
    set once rerun has loaded the file; the viewer stays open after ``twin view`` returns."""
    import tempfile

    from twin.errors import RecordingError
    from twin.recording.screenshot import mcap_layout
    from twin.recording.viewer_process import open_with_layout

    log = Path(tempfile.mkstemp(prefix="twin-view-", suffix=".log")[1])
    try:
        loaded = open_with_layout(exe, mcap, log, timeline=MCAP_TIMELINE,
                                  layout=mcap_layout(mcap), headless=headless,
                                  size=(1280, 720) if headless else None)
    except RecordingError as error:
        print(f"twin: error: {error} (viewer output: {log})", file=sys.stderr)
        return EXIT_FAILED
    print(f"opened {mcap} in the rerun viewer at {loaded.client.url} with the twin's layout "
          f"(top view and events; viewer output: {log})")
    return EXIT_OK
