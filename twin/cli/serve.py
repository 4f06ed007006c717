"""``twin serve``: the twin in real time behind a QTM RT server and a robot command endpoint."""

from __future__ import annotations

import argparse
import asyncio
import errno
import gc
import logging
import socket
import sys
from pathlib import Path

from twin.cli import EXIT_FAILED, EXIT_OK
from twin.cli.common import add_scenario_arguments, bind_host, check_listen
from twin.errors import CServerError, ScenarioError
from twin.lab.robot_protocol import DEFAULT_ROBOT_PORT, MAX_TIMEOUT_MS
from twin.qtm.config import DEFAULT_SAVE_DIR
from twin.qtm.discovery import DISCOVERY_PORT
from twin.qtm.server import DEFAULT_QTM_PORT
from twin.scenario import Scenario, load_scenario
from twin.standin.robot_server import ROBOT_SERVERS
from twin.standin.serve import ServeConfig, TwinServer, fleet_robot_ports, serve

BIND_ERRORS = (errno.EADDRINUSE, errno.EADDRNOTAVAIL, errno.EACCES, errno.EAFNOSUPPORT)
READY_PREFIX = "twin serve: ready"
"""First stdout line once both ports are bound: ``twin serve: ready qtm=H:P robot=H:P``."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "serve", help="run the twin in real time behind a QTM RT server and a robot endpoint",
        description="Run the scenario paced to the wall clock. QTM clients (e.g. Qualisys' "
        "qtm-rt) get 6D frames at the MoCap rate; the robot endpoint (docs/robot-protocol.md) "
        "takes wheel commands. The clock starts at the first non-zero wheel command.",
    )
    add_scenario_arguments(parser)
    parser.add_argument("--host", default="127.0.0.1", type=bind_host,
                        help="address to bind both servers (default: loopback only)")
    parser.add_argument("--qtm-port", type=int, default=DEFAULT_QTM_PORT,
                        help=f"QTM RT port, little-endian (default {DEFAULT_QTM_PORT}; 0: any)")
    parser.add_argument("--robot-port", type=int, default=DEFAULT_ROBOT_PORT,
                        help=f"robot command port (default {DEFAULT_ROBOT_PORT}; 0: any); a "
                        "fleet's robot i listens on this + i (0: each on a free one)")
    parser.add_argument("--body", default=None,
                        help="rigid-body name of the robot (default 'khepera'; a fleet's bodies "
                        "are named as its robots)")
    parser.add_argument("--target-body", default=None,
                        help="also stream the target as a rigid body of this name (a moving "
                        "target is always streamed, as 'target' unless named here)")
    parser.add_argument("--start", choices=("command", "now"), default="command",
                        help="start the clock at the first wheel command (default) or now")
    parser.add_argument("--linger-s", type=float, default=2.0,
                        help="keep serving this long after the scenario ends [s]")
    parser.add_argument("--robot-timeout-ms", type=int, default=1000,
                        help="on-robot command timeout of every connection [ms], 1..60000 "
                        "(a client sets its own with T; the commanding client's is in force)")
    parser.add_argument("--wait-for-trigger", action="store_true",
                        help="a QTM Start waits for a Trig command (QTM's external trigger)")
    parser.add_argument("--robot-server", choices=ROBOT_SERVERS, default="python",
                        help="who serves the robot protocol: the twin's Python endpoint "
                        "(default) or the robot's own C server (robot/, `make -C robot host`), "
                        "its libkhepera shim driving the twin's wheels")
    parser.add_argument("--save-dir", type=Path, default=None,
                        help="folder where a QTM client's Save writes its TSV export "
                        f"(default {DEFAULT_SAVE_DIR}; never the working directory)")
    parser.add_argument("--no-discovery", action="store_true",
                        help=f"do not answer QTM discovery packets (UDP {DISCOVERY_PORT} on "
                        "--host)")
    parser.add_argument("--truth", type=Path, default=None,
                        help="write the ground truth CSV here (and serve.json beside it); "
                        "an existing file is refused unless --overwrite")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing --truth file (and its serve.json)")
    parser.add_argument("--quiet", action="store_true", help="log warnings only")
    parser.set_defaults(func=run)


ROBOT_LINE_PREFIX = "twin serve: robot"
"""A fleet's stdout, one line per robot before the ready line: ``twin serve: robot NAME=H:P``."""


def ready_line(server: TwinServer) -> str:
    host = server.config.host
    return f"{READY_PREFIX} qtm={host}:{server.qtm_port} robot={host}:{server.robot_port}"


def robot_lines(server: TwinServer) -> list[str]:
    """A fleet's robot endpoints, one line each (none for one robot)."""
    if server.scenario.fleet is None:
        return []
    host = server.config.host
    return [f"{ROBOT_LINE_PREFIX} {name}={host}:{port}"
            for name, port in server.robot_ports.items()]


def robot_ports(args: argparse.Namespace, scenario: Scenario) -> list[tuple[str, int]]:
    """(option, port) of every robot endpoint to probe: one, or a fleet's robot_port + i."""
    if scenario.fleet is None:
        return [("--robot-port", args.robot_port)]
    ports = fleet_robot_ports(args.robot_port, len(scenario.fleet.members))
    if ports[-1] > 65535:
        raise ScenarioError("--robot-port", args.robot_port, f"leaves no room for "
                            f"{len(ports)} robots on robot-port + i <= 65535")
    return [(f"--robot-port (robot {name})", port)
            for name, port in zip(scenario.fleet.names, ports, strict=True)]


def check_arguments(args: argparse.Namespace) -> None:
    """Ports, timeout, linger and the truth file, refused before anything binds (exit 2); an
    empty ``--host`` is refused when parsed (``common.bind_host``)."""
    for option, port in (("--qtm-port", args.qtm_port), ("--robot-port", args.robot_port)):
        if not 0 <= port <= 65535:
            raise ScenarioError(option, port, "must be a TCP port in 0..65535 (0: any free one)")
    if not 1 <= args.robot_timeout_ms <= MAX_TIMEOUT_MS:
        raise ScenarioError("--robot-timeout-ms", args.robot_timeout_ms,
                            f"must be in 1..{MAX_TIMEOUT_MS} ms: the robot's safety timeout "
                            "cannot be switched off")
    if not 0 <= args.linger_s <= 3600:
        raise ScenarioError("--linger-s", args.linger_s, "must be in [0, 3600] s")
    if args.truth is not None:
        check_truth_path(args.truth, args.overwrite)
    if args.save_dir is not None and args.save_dir.exists() and not args.save_dir.is_dir():
        raise ScenarioError("--save-dir", str(args.save_dir), "is a file; give a folder")


def check_truth_path(path: Path, overwrite: bool) -> None:
    """The truth file can be written (its folder is created now) and replaces nothing unasked."""
    if path.is_dir():
        raise ScenarioError("--truth", str(path), "is a folder; give a file name (truth.csv)")
    if not overwrite:
        for existing in (path, path.parent / "serve.json"):
            if existing.exists() and existing.stat().st_size > 0:
                raise ScenarioError("--truth", str(path), f"{existing.name} already exists "
                                    "there: pass --overwrite to replace it, or another path")
    existed = path.exists()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a", encoding="utf-8"):
            pass
        if not existed:  # a probe: serve writes it at the end
            path.unlink()
    except OSError as error:
        raise ScenarioError("--truth", str(path),
                            f"cannot be written: {error.strerror or error}") from None


def run(args: argparse.Namespace) -> int:
    check_arguments(args)
    scenario = load_scenario(args.scenario, args.overrides)
    if scenario.fleet is not None and args.body is not None:
        raise ScenarioError("--body", args.body, "is for one robot: a fleet's bodies are named "
                            f"as its robots ({', '.join(scenario.fleet.names)})")
    body = args.body or "khepera"
    check_listen(args.host, [("--qtm-port", args.qtm_port), *robot_ports(args, scenario)])
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(message)s")
    config = ServeConfig(host=args.host, qtm_port=args.qtm_port, robot_port=args.robot_port,
                         body=body, target_body=args.target_body, start=args.start,
                         linger_s=args.linger_s, robot_timeout_ms=args.robot_timeout_ms,
                         wait_for_trigger=args.wait_for_trigger,
                         robot_server=args.robot_server, save_dir=args.save_dir,
                         discovery_port=None if args.no_discovery else DISCOVERY_PORT)

    def ready(server: TwinServer) -> None:
        # What exists now (MuJoCo model, scenario, libraries) stays: out of the collector's full
        # scans, which took 100-120 ms on the serving loop (twice in 15 s; 3 ms after freezing).
        gc.collect()
        gc.freeze()
        for line in robot_lines(server):
            print(line, flush=True)
        print(ready_line(server), flush=True)
        bodies = (f"bodies {', '.join(scenario.fleet.names)}" if scenario.fleet
                  else f"body {body!r}")
        print(f"twin serve: {scenario.name}, {scenario.duration_s:g} s, MoCap "
              f"{scenario.mocap.rate_hz:g} Hz, {bodies}"
              f"{f', target body {server.target_body!r}' if server.target_body else ''}"
              f"; clock starts "
              f"{'now' if args.start == 'now' else 'at the first wheel command'}", flush=True)

    try:
        report = asyncio.run(serve(scenario, config, args.truth, ready))
    except OSError as error:  # bind: a port in use, an address this host does not have
        if not isinstance(error, socket.gaierror) and error.errno not in BIND_ERRORS:
            raise
        raise ScenarioError("--host/--qtm-port/--robot-port",
                            f"{args.host}:{args.qtm_port},{args.robot_port}",
                            f"cannot listen there: {error.strerror or error}") from None
    except CServerError as error:  # the C server's own bind failure is the same mistake
        reason = str(error).rpartition("cannot listen on ")[2]
        if not reason or reason == str(error):
            raise
        raise ScenarioError("--host/--robot-port", f"{args.host}:{args.robot_port}",
                            f"the C robot server cannot listen there: "
                            f"{reason.partition(': ')[2] or reason}") from None
    print(f"twin serve: {report['frames_published']} frames published "
          f"(late mean {_ms(report['publish_late_mean_s'])}, max "
          f"{_ms(report['publish_late_max_s'])}), {report['wheel_commands']} wheel commands, "
          f"closest approach {_m(report['min_range_true_m'])}", flush=True)
    if report["error"]:
        print(f"twin serve: error: {report['error']}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _ms(value: float | None) -> str:
    return "n/a" if value is None else f"{1000 * value:.2f} ms"


def _m(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.4f} m"
