"""Arguments shared by every command that takes a scenario."""

from __future__ import annotations

import argparse

from twin.paths import DEFAULT_SCENARIO


def add_scenario_arguments(parser: argparse.ArgumentParser, *, optional: bool = True) -> None:
    """Add ``SCENARIO`` (default: the paper's multi-entry case) and repeatable ``--set``."""
    if optional:
        parser.add_argument(
            "scenario", nargs="?", default=str(DEFAULT_SCENARIO),
            help=f"scenario TOML file (default: {DEFAULT_SCENARIO.name})",
        )
    else:
        parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override a scenario key by dotted path, e.g. --set controller.kappa=0.05 "
        "(top-level keys bare: --set duration_s=40); the value is parsed as TOML",
    )
