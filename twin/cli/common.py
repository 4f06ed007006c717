"""Arguments shared by every command that takes a scenario."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import tomli_w

from twin.errors import ScenarioError, ScenarioFileError
from twin.paths import DEFAULT_SCENARIO
from twin.scenario.overrides import unset_item
from twin.scenario.toml_io import read_toml


def add_scenario_arguments(parser: argparse.ArgumentParser, *, optional: bool = True) -> None:
    """Add ``SCENARIO`` (default: the paper's multi-entry case) and repeatable ``--set``."""
    if optional:
        parser.add_argument(
            "scenario", nargs="?", default=str(DEFAULT_SCENARIO),
            help=f"scenario TOML file (default: {DEFAULT_SCENARIO.name})",
        )
    else:
        parser.add_argument("scenario", help="scenario TOML file")
    add_override_arguments(parser)


def add_override_arguments(parser: argparse.ArgumentParser) -> None:
    """Add repeatable ``--overrides FILE.toml`` and ``--set KEY=VALUE``, both into
    ``args.overrides`` ("key=value" strings): every file's keys first, in the order given,
    then every ``--set``, so ``--set`` wins."""
    parser.add_argument(
        "--overrides", action=_OverridesFile, metavar="FILE.toml", dest="overrides", default=[],
        help="scenario keys from a TOML file in their sections (e.g. the FIT.toml of `twin "
        "calibrate`); applied before --set",
    )
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override a scenario key by dotted path, e.g. --set controller.kappa=0.05 "
        "(top-level keys bare: --set duration_s=40); the value is parsed as TOML",
    )
    parser.add_argument(
        "--unset", dest="overrides", action=_UnsetAction, default=[], metavar="KEY",
        help="remove a key the file sets, in order with --set, e.g. --unset controller.delta "
        "--unset controller.kappa to run a user law on a BLF scenario",
    )


def override_items(path: str) -> list[str]:
    """A TOML file of scenario keys as ``--set`` items: ``[link] latency_s = 0.035`` ->
    ``"link.latency_s=0.035"`` (top-level keys bare). A table value stays a table
    (``[expect] min_range_m = { min = 0.45 }`` -> ``"expect.min_range_m={min = 0.45}"``), and
    ``[controller.params]`` gives one ``controller.params.<name>`` item per key."""
    items = []
    for name, value in read_toml(path).items():
        pairs = value.items() if isinstance(value, dict) else [(None, value)]
        for key, item in pairs:
            dotted = name if key is None else f"{name}.{key}"
            if dotted == PARAMS_TABLE and isinstance(item, dict):
                items += [f"{dotted}.{param}={inline_toml(v)}" for param, v in item.items()]
            else:
                items.append(f"{dotted}={inline_toml(item)}")
    return items


PARAMS_TABLE = "controller.params"


def inline_toml(value: Any) -> str:
    """A value as one line of TOML that ``--set`` parses back: tables inline
    (``{min = 0.45}``), arrays bracketed, scalars as tomli_w writes them."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {inline_toml(v)}"
                               for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(inline_toml(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).partition("=")[2].strip()


def _toml_key(key: str) -> str:
    return tomli_w.dumps({key: 0}).partition("=")[0].strip()


def bind_host(text: str) -> str:
    """``--host`` of a server: an address to bind. An empty one (``--host ''``), which the
    socket layer takes for every interface, is refused: that must be said as ``0.0.0.0`` (or
    ``::``) so that nobody opens the robot to the network by accident."""
    if not text.strip():
        raise argparse.ArgumentTypeError(
            f"{text!r} would bind every interface: give 0.0.0.0 (or ::) to mean that, or an "
            "address such as 127.0.0.1")
    return text.strip()


def check_listen(host: str, ports: Sequence[tuple[str, int]]) -> None:
    """Refuse, before anything starts, a port (not 0) that cannot be bound on ``host``:
    ``ScenarioError(option, "host:port", "cannot listen there: <reason>")`` (exit 2, one line).
    The port is bound and released at once (SO_REUSEADDR, as the servers bind)."""
    import socket

    for option, port in ports:
        if not port:
            continue
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
            family, kind, proto, _name, address = infos[0]
            with socket.socket(family, kind, proto) as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                probe.bind(address)
                probe.listen(1)
        except OSError as error:
            raise ScenarioError(option, f"{host}:{port}",
                                f"cannot listen there: {error.strerror or error}") from None


class _UnsetAction(argparse.Action):
    """``--unset KEY``: an ``unset:KEY`` item in ``args.overrides``, in order with ``--set``."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        current: Sequence[str] = getattr(namespace, self.dest) or []
        setattr(namespace, self.dest, [*current, unset_item(str(values))])


class _OverridesFile(argparse.Action):
    """``--overrides FILE``: its items go before every ``--set`` item (after earlier files)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        try:
            items = override_items(str(values))
        except ScenarioFileError as error:
            parser.error(f"--overrides: {error}")
        current: Sequence[str] = getattr(namespace, self.dest) or []
        count = getattr(namespace, "_override_file_items", 0)
        setattr(namespace, self.dest, [*current[:count], *items, *current[count:]])
        namespace._override_file_items = count + len(items)
        namespace.override_files = [*getattr(namespace, "override_files", []), Path(values)]
