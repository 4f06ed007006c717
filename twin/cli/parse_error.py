"""argparse's refusal as one line: ``twin serve: error: argument --host: ... (see `twin serve
--help`)``, exit 2, instead of its usage block of 7 to 9 lines before the error.

Imports nothing beyond the standard library, so the parser's error path stays as light as
``twin --help``.
"""

from __future__ import annotations

import argparse
from typing import NoReturn

EXIT_INVALID = 2


def one_line_error(parser: argparse.ArgumentParser, message: str) -> NoReturn:
    """Print ``<prog>: error: <message> (see `<prog> --help`)`` on stderr and exit 2.

    ``message`` is argparse's, folded onto one line (its "invalid choice" lists can wrap)."""
    text = " ".join(message.split())
    parser.exit(EXIT_INVALID, f"{parser.prog}: error: {text} (see `{parser.prog} --help`)\n")
