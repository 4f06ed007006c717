"""The ``twin`` command line: one module per sub-command, each with ``add_parser`` and ``run``.

Exit status everywhere: 0 success (certified / all expectations hold), 1 valid input but a failed
verdict (not certified, expectation failed, run error), 2 invalid input (message names key, value
and rule; no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from twin.errors import ScenarioError, ScenarioFileError, TwinError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2

COMMANDS = ("check", "run", "inspect", "plot", "view", "sweep", "serve", "lab", "dryrun",
            "replay", "calibrate")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 too; keep its one-line style
        self.print_usage(sys.stderr)
        self.exit(EXIT_INVALID, f"twin: error: {message}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``only`` just that sub-command's (its module alone is imported,
    so ``twin run`` does not pay for importing the lab, sweep and recording commands)."""
    parser = _Parser(prog="twin", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS if only is None else (only,):
        module = importlib.import_module(f"twin.cli.{name}")
        module.add_parser(subparsers)
    return parser


def _command_word(argv: Sequence[str]) -> str | None:
    first = next((word for word in argv if not word.startswith("-")), None)
    return first if first in COMMANDS else None


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_word(argv))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ScenarioError, ScenarioFileError) as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_INVALID
    except TwinError as error:
        print(f"twin: error: {error}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("twin: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `twin inspect RUN | head`: the reader left; nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
