"""``twin view RUN_DIR``: open the run's recording in the rerun viewer, or say how to, or take
a picture of it.

With a display (macOS, Windows, or ``DISPLAY`` / ``WAYLAND_DISPLAY`` set) the ``rerun`` viewer
of this environment is started in the background on ``run.rrd``. Without one (a server, CI,
SSH without X forwarding), or with ``--print``, it prints the commands to run elsewhere.
``--screenshot PNG [--at T_S] [--size WxH]`` needs no display: the viewer runs headless, the
time cursor is set to ``T_S`` and the picture saved (``recording.screenshot``).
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
    parser.add_argument("run_dir", type=Path, help="run folder (or a .rrd file)")
    parser.add_argument("--print", dest="print_only", action="store_true",
                        help="only print the commands, do not start a viewer")
    parser.add_argument("--screenshot", type=Path, metavar="PNG",
                        help="save a picture of the recording as the viewer shows it, with "
                             "no display needed (headless viewer, software rendering if no GPU)")
    parser.add_argument("--at", type=float, metavar="T_S",
                        help="with --screenshot: the time cursor, seconds of simulation time "
                             "(default: the end of the run)")
    parser.add_argument("--size", default="1280x720", metavar="WxH",
                        help="with --screenshot: the window size in pixels (default 1280x720)")
    parser.set_defaults(func=run)


def has_display(environ: Mapping[str, str] = os.environ, platform: str = sys.platform) -> bool:
    """Whether a desktop viewer window can be shown here."""
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def recording_path(target: Path) -> Path | None:
    from twin.recording.readback import RRD_NAME

    if target.is_file() and target.suffix == ".rrd":
        return target
    path = target / RRD_NAME
    return path if path.is_file() else None


def instructions(rrd: Path, reason: str) -> str:
    from twin.recording.readback import MCAP_NAME

    mcap = rrd.with_name(MCAP_NAME)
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
        f"      twin view {rrd.parent} --screenshot view.png --at 4 [--size 1920x1080]",
    ]
    if mcap.exists():
        lines.append(f"  the same run for Foxglove: open {mcap} in Foxglove (3D, Plot, Log panels)")
    return "\n".join(lines)


def screenshot(rrd: Path, args: argparse.Namespace) -> int:
    """``--screenshot``: the picture, or a one-line error (2: bad option, 1: viewer failed)."""
    from twin.errors import RecordingError
    from twin.recording.screenshot import parse_size, take_screenshot

    try:
        size = parse_size(args.size)
        if args.at is not None and not args.at >= 0.0:
            raise ValueError(f"--at {args.at:g}: must be a time >= 0 s")
    except ValueError as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_INVALID
    try:
        shot = take_screenshot(rrd, args.screenshot, at_s=args.at, size=size)
    except ValueError as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_INVALID
    except RecordingError as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_FAILED
    print(f"wrote {shot.path} ({size[0]}x{size[1]}, {rrd} at t = {shot.at_s:.3f} s "
          f"of {shot.end_s:.3f} s)")
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    from twin.recording.readback import RRD_NAME, rerun_executable

    rrd = recording_path(args.run_dir)
    if rrd is None:
        print(f"twin: error: {args.run_dir}: no {RRD_NAME} here (run without --no-record?)",
              file=sys.stderr)
        return EXIT_INVALID
    if args.screenshot is not None:
        return screenshot(rrd, args)
    if args.at is not None:
        print("twin: error: --at needs --screenshot PNG", file=sys.stderr)
        return EXIT_INVALID
    exe = rerun_executable()
    if args.print_only:
        print(instructions(rrd, "Not starting a viewer (--print)"))
    elif exe is None:
        print(instructions(rrd, "No rerun viewer binary found in this environment"))
    elif not has_display():
        print(instructions(rrd, "No display here (DISPLAY and WAYLAND_DISPLAY are unset)"))
    else:
        process = subprocess.Popen(
            [exe, str(rrd)], start_new_session=True,
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        print(f"opened {rrd} in the rerun viewer (pid {process.pid})")
    return EXIT_OK
