"""``twin serve``: the twin in real time behind a QTM RT server and a robot command endpoint."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

from twin.cli import EXIT_FAILED, EXIT_OK
from twin.cli.common import add_scenario_arguments
from twin.lab.qtm_server import DEFAULT_QTM_PORT
from twin.lab.robot_protocol import DEFAULT_ROBOT_PORT
from twin.lab.serve import ServeConfig, TwinServer, serve
from twin.scenario import load_scenario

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
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind both servers (default: loopback only)")
    parser.add_argument("--qtm-port", type=int, default=DEFAULT_QTM_PORT,
                        help=f"QTM RT port, little-endian (default {DEFAULT_QTM_PORT}; 0: any)")
    parser.add_argument("--robot-port", type=int, default=DEFAULT_ROBOT_PORT,
                        help=f"robot command port (default {DEFAULT_ROBOT_PORT}; 0: any)")
    parser.add_argument("--body", default="khepera", help="rigid-body name of the robot")
    parser.add_argument("--target-body", default=None,
                        help="also stream the target as a rigid body of this name")
    parser.add_argument("--start", choices=("command", "now"), default="command",
                        help="start the clock at the first wheel command (default) or now")
    parser.add_argument("--linger-s", type=float, default=2.0,
                        help="keep serving this long after the scenario ends [s]")
    parser.add_argument("--robot-timeout-ms", type=int, default=1000,
                        help="initial on-robot command timeout [ms] (0: none)")
    parser.add_argument("--robot-server", choices=("python", "c"), default="python",
                        help="who serves the robot protocol: the twin's Python endpoint "
                        "(default) or the robot's own C server (robot/, `make -C robot host`), "
                        "its libkhepera shim driving the twin's wheels")
    parser.add_argument("--truth", type=Path, default=None,
                        help="write the ground truth CSV here (and serve.json beside it)")
    parser.add_argument("--quiet", action="store_true", help="log warnings only")
    parser.set_defaults(func=run)


def ready_line(server: TwinServer) -> str:
    host = server.config.host
    return f"{READY_PREFIX} qtm={host}:{server.qtm_port} robot={host}:{server.robot_port}"


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(message)s")
    config = ServeConfig(host=args.host, qtm_port=args.qtm_port, robot_port=args.robot_port,
                         body=args.body, target_body=args.target_body, start=args.start,
                         linger_s=args.linger_s, robot_timeout_ms=args.robot_timeout_ms,
                         robot_server=args.robot_server)

    def ready(server: TwinServer) -> None:
        print(ready_line(server), flush=True)
        print(f"twin serve: {scenario.name}, {scenario.duration_s:g} s, MoCap "
              f"{scenario.mocap.rate_hz:g} Hz, body {args.body!r}; clock starts "
              f"{'now' if args.start == 'now' else 'at the first wheel command'}", flush=True)

    report = asyncio.run(serve(scenario, config, args.truth, ready))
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
