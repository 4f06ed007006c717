"""The ``twin`` command line: one module per sub-command, each with ``add_parser`` and ``run``.

Exit status everywhere: 0 success (certified / all expectations hold), 1 valid input but a failed
verdict (not certified, expectation failed, run error), 2 invalid input or an environment mistake
(a folder that cannot be written, a port in use; one line naming key, value and rule), 3 an
internal error (a bug: one line on the terminal, the traceback in a log file it names), 130
interrupted (Ctrl-C or SIGTERM, handled the same way). No traceback ever reaches the terminal.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from twin.cli.parse_error import one_line_error
from twin.errors import ScenarioError, ScenarioFileError, TwinError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130

COMMAND_HELP: dict[str, str] = {
    "check": "print the design certificate (Assumption 1, Delta, Theta, kappa, wheels)",
    "run": "run a scenario headless and write summary.json, trace.csv, run.rrd, run.mcap",
    "inspect": "print what a run folder recorded (summary, trace, run.rrd, run.mcap)",
    "plot": "write PNG figures (trajectory; range, bearing, control) into a run folder",
    "view": "open a run's run.rrd (or a run.mcap) in the rerun viewer, print how to, or "
            "--screenshot it",
    "sweep": "Monte Carlo / grid sweep of a scenario: results.csv, sweep.json, report.md",
    "serve": "run the twin in real time behind a QTM RT server and a robot endpoint",
    "lab": "run the controller on QTM frames and send wheel commands to the robot",
    "dryrun": "run serve + lab on loopback in real time and compare with offline",
    "replay": "replay a lab run's commands in the twin; H-second prediction errors",
    "calibrate": "fit scenario keys (latencies, [robot_model]) to lab runs",
}
"""One line per sub-command for ``twin --help``, which imports no sub-command module (so it
starts at once); each module's ``add_parser`` uses the same line (a test compares them)."""

COMMANDS = tuple(COMMAND_HELP)

DESCRIPTION = ("The Khepera IV digital twin: run, check, record, sweep and serve the range-based "
               "safe\ncircumnavigation law. `twin COMMAND --help` lists a command's options.")
EPILOG = ("exit status: 0 ok, 1 a failed verdict, 2 invalid input (one line naming key, value "
          "and rule),\n3 an internal error (traceback in the log file it names), 130 interrupted.")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2, not argparse's usage block
        one_line_error(self, message)


def package_version() -> str:
    """The version of the twin package (``twin.__version__``, the one in pyproject.toml)."""
    from twin import __version__

    return __version__


def build_parser(only: str | None = None, *, full: bool = False) -> argparse.ArgumentParser:
    """The parser of ``twin`` and its sub-commands.

    With ``only``, just that sub-command's parser is real (its module alone is imported, so
    ``twin run`` does not pay for importing the lab, sweep and recording commands). Without it,
    every sub-command is a stub carrying its one-line help (``twin --help``, ``twin --version``
    and a mistyped command import nothing heavy), unless ``full`` imports them all.
    """
    parser = _Parser(prog="twin", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"twin {package_version()}")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    names = COMMANDS if only is None else (only,)
    for name in names:
        if only is None and not full:
            subparsers.add_parser(name, help=COMMAND_HELP[name])
            continue
        module = importlib.import_module(f"twin.cli.{name}")
        module.add_parser(subparsers)
    return parser


def _command_word(argv: Sequence[str]) -> str | None:
    first = next((word for word in argv if not word.startswith("-")), None)
    return first if first in COMMANDS else None


def _on_sigterm(signum: int, frame: object) -> None:
    """SIGTERM does what Ctrl-C does: the handler in force for SIGINT runs (asyncio's, which
    cancels the served task so its ``finally`` writes the files; or the default, which raises
    ``KeyboardInterrupt``)."""
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler):
        handler(signal.SIGINT, frame)
    else:
        raise KeyboardInterrupt


def install_sigterm() -> Any:
    """Route SIGTERM to the SIGINT handling; returns the handler it replaced (main thread only;
    elsewhere a no-op returning None)."""
    with contextlib.suppress(ValueError):  # not the main thread (main() from a test thread)
        return signal.signal(signal.SIGTERM, _on_sigterm)
    return None


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    previous = install_sigterm()
    try:
        return _run(argv)
    finally:
        _release_folders()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def entry() -> None:
    """The ``twin`` command: ``main`` and the process's exit status.

    A process started in the background by a shell without job control inherits SIGINT
    ignored, and one started by a thread that blocks it inherits it blocked; the twin takes it
    back (Python's ``KeyboardInterrupt``), so that ``kill -INT`` ends a run with its files
    closed and its summary written, as Ctrl-C and SIGTERM do.

    A rerun stream whose file writer stopped (a full disk) cannot be disconnected in rerun 0.41:
    it would wait forever at interpreter exit, so then the process ends with ``os._exit``, after
    its output is flushed and every other file is closed.
    """
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})  # inherited
    code = main()
    rerun_stream = sys.modules.get("twin.recording.rerun_stream")
    if rerun_stream is not None and rerun_stream.ABANDONED:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def _release_folders() -> None:
    """Give up the output folders the command claimed (the process may go on: tests, scripts)."""
    claim = sys.modules.get("twin.recording.folder_claim")
    if claim is not None:
        for folder in claim.held_folders():
            claim.release_folder(folder)


def _run(argv: Sequence[str]) -> int:
    try:
        args = build_parser(_command_word(argv)).parse_args(argv)
        return int(args.func(args))
    except (ScenarioError, ScenarioFileError) as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_INVALID
    except TwinError as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("twin: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `twin inspect RUN | head`: the reader left; nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as error:  # the environment: a full disk, a read-only folder, a port in use
        print(f"twin: error: {describe_os_error(error)}", file=sys.stderr)
        return EXIT_INVALID
    except Exception as error:  # a bug: one line here, the traceback in a file
        from twin.cli.crash import write_crash_log

        where = write_crash_log(error, argv)
        text = " ".join(str(error).split())[:200]
        print(f"twin: internal error: {type(error).__name__}: {text} (details in {where})",
              file=sys.stderr)
        return EXIT_INTERNAL


def describe_os_error(error: OSError) -> str:
    """``path: reason`` for an ``OSError`` (both file names for a rename)."""
    reason = error.strerror or str(error) or type(error).__name__
    names = [str(n) for n in (error.filename, error.filename2) if n is not None]
    return f"{' -> '.join(names)}: {reason}" if names else reason


if __name__ == "__main__":
    sys.exit(main())
