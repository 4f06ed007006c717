"""``twin sweep``: many runs of one scenario (local processes or Dask), a results table, a report.

Exit status: 0 when no certified run breached r_s and no run failed; 1 when a certified run
breached or any run failed; 2 for an invalid sweep file or output folder (nothing runs); 130 after
Ctrl-C or SIGTERM (the table holds every finished run; continue with ``--resume``, which refuses
a sweep that differs in any way from the one the folder was started with).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from twin.cli.run import refuse_wrong_file
from twin.errors import SweepInterruptedError
from twin.paths import LOGS_DIR
from twin.recording.folder_claim import claim_folder
from twin.scenario import Scenario
from twin.sim.engine import engine_choice
from twin.sweeps.execute import execution_record, make_executor, run_sweep
from twin.sweeps.expand import check_note
from twin.sweeps.identity import IDENTITY_NAME, SWEEP_OUTPUTS, check_identity, write_identity
from twin.sweeps.progress import ProgressBar
from twin.sweeps.report import exit_status, write_report
from twin.sweeps.spec import SweepError, SweepSpec, check_runs, expand, load_sweep
from twin.sweeps.table import ResultsTable, columns_for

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


def _note_a_stale_compiled_loop(first: Scenario | None) -> None:
    """One line when the runs will take the Python loop because the compiled one is stale."""
    if first is not None:
        choice = engine_choice(first, "auto")
        if choice.stale:
            print(f"twin sweep: note: running the Python loop: {choice.reason}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise SweepError("--workers", args.workers, "must be in 1..1024")
    if args.resume and args.overwrite:
        raise SweepError("--overwrite", True, "cannot go with --resume (it would remove the runs "
                         "to resume)")
    _refuse_retired_executor(args)
    refuse_wrong_file(args.sweep, "sweep")
    spec = load_sweep(args.sweep)
    for note in spec.notes:
        print(f"twin sweep: note: {note}", file=sys.stderr)
    runs = expand(spec)
    _note_a_stale_compiled_loop(check_runs(spec, runs))
    note = check_note(spec, runs)
    if note:
        print(f"twin sweep: note: {note}", file=sys.stderr)
    out_dir = args.out if args.out is not None else LOGS_DIR / "sweeps" / spec.name
    claim_folder(out_dir, sweep_outputs(spec, out_dir), overwrite=args.overwrite,
                 resume=args.resume, command="twin sweep", inputs=(spec.path, spec.base),
                 hint="pass --resume to continue the sweep in it, --overwrite to replace it, "
                 "or choose another folder")
    if args.resume:
        note = check_identity(out_dir, spec)
        if note:
            print(f"twin sweep: note: {note}", file=sys.stderr)
    if args.scheduler and args.workers is not None:
        print("twin sweep: note: --workers is ignored with --scheduler", file=sys.stderr)
    table = ResultsTable.open(out_dir / "results.csv", columns_for(spec), resume=args.resume)
    table.verify(runs)
    if not (out_dir / IDENTITY_NAME).exists():
        write_identity(out_dir, spec)
    _keep_sweep_file(spec, out_dir)
    executor = make_executor(args.workers, args.scheduler)
    fn = _run_function(out_dir if args.record else None)
    bar = ProgressBar(started_with=len(table.done), enabled=False if args.quiet else None)
    before = len(table.done)
    interrupted = False
    try:
        wall_s = run_sweep(runs, table, executor, fn, on_row=bar)
    except SweepInterruptedError:
        interrupted, wall_s = True, None
    finally:
        bar.close()
    rows = table.rows()
    execution = execution_record(executor, before, len(rows), wall_s)
    summary = write_report(out_dir, spec, runs, rows, execution)
    if interrupted:
        print(f"twin sweep: interrupted: {len(rows)} of {len(runs)} runs are in {table.path}; "
              "continue with --resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    code = exit_status(summary)
    if not args.quiet or code:
        stream = sys.stdout if code == 0 else sys.stderr
        print(f"{summary['finding']}\n  -> {out_dir / 'report.md'}", file=stream)
    return code


def sweep_outputs(spec: SweepSpec, out_dir: Path) -> tuple[str, ...]:
    """What this sweep writes into ``out_dir``: ``SWEEP_OUTPUTS``, less the copy of the sweep
    file when the sweep file is that copy (``twin sweep d/sweep.toml --out d``)."""
    target = out_dir / "sweep.toml"
    if target.exists() and target.samefile(spec.path):
        return tuple(name for name in SWEEP_OUTPUTS if name != "sweep.toml")
    return SWEEP_OUTPUTS


def _keep_sweep_file(spec: SweepSpec, out_dir: Path) -> None:
    """A copy of the sweep file beside its results (never over the file itself)."""
    target = out_dir / "sweep.toml"
    if not (target.exists() and target.samefile(spec.path)):
        shutil.copyfile(spec.path, target)


def _run_function(record_dir: Path | None):
    from functools import partial

    from twin.sweeps.execute import execute_run

    if record_dir is None:
        return execute_run
    return partial(execute_run, record_dir=str(record_dir / "runs"))
