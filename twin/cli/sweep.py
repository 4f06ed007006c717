"""``twin sweep``: many runs of one scenario (local processes or Dask), a results table, a report.

Exit status: 0 when no certified run breached r_s and no run failed; 1 when a certified run
breached or any run failed; 2 for an invalid sweep file or output folder (nothing runs); 130 after
Ctrl-C or SIGTERM (the table holds every finished run; continue with ``--resume``, which refuses
a sweep that differs in any way from the one the folder was started with).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twin.api.sweep_results import sweep
from twin.cli.run import refuse_wrong_file
from twin.errors import SweepError
from twin.sweeps.report import exit_status

EXIT_INTERRUPTED = 130


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sweep", help="Monte Carlo / grid sweep of a scenario: results.csv, sweep.json, report.md",
        description=__doc__.replace("``", ""),
    )
    parser.add_argument("sweep", type=Path, help="sweep TOML file (see docs/sweeps.md)")
    parser.add_argument("--out", type=Path, help="output folder (default: logs/sweeps/<name>/)")
    parser.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on this Dask distributed scheduler (tcp://host:port) instead")
    parser.add_argument("--resume", action="store_true",
                        help="continue the sweep in --out, skipping runs already in results.csv")
    parser.add_argument("--overwrite", action="store_true",
                        help="reuse a non-empty --out folder: remove what a sweep writes there "
                        "(and only that) first")
    parser.add_argument("--record", action="store_true",
                        help="also write every run's folder as `twin run` does (runs/run-NNNNNN/)")
    parser.add_argument("--executor", choices=("auto", "process", "batched"), default="auto",
                        help="auto and process (the same): one run per worker process, each on "
                        "the compiled loop where it applies; batched was retired (docs/sweeps.md)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")
    parser.set_defaults(func=run)


def _refuse_retired_executor(args: argparse.Namespace) -> None:
    if args.executor == "batched":
        raise SweepError("--executor", "batched", "was retired: worker processes on the compiled "
                         "loop are as fast (docs/sweeps.md); use auto or process")


def run(args: argparse.Namespace) -> int:
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise SweepError("--workers", args.workers, "must be in 1..1024")
    if args.resume and args.overwrite:
        raise SweepError("--overwrite", True, "cannot go with --resume (it would remove the runs "
                         "to resume)")
    _refuse_retired_executor(args)
    refuse_wrong_file(args.sweep, "sweep")
    result = sweep(args.sweep, out=args.out, workers=args.workers, scheduler=args.scheduler,
                   progress=not args.quiet, overwrite=args.overwrite, resume=args.resume,
                   record=args.record)
    if result.interrupted:
        print(f"twin sweep: interrupted: {len(result.rows)} of {len(result.runs)} runs are in "
              f"{result.out / 'results.csv'}; continue with --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    code = exit_status(result.summary)
    if not args.quiet or code:
        stream = sys.stdout if code == 0 else sys.stderr
        print(f"{result.summary['finding']}\n  -> {result.out / 'report.md'}", file=stream)
    return code
