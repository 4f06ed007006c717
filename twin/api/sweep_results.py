"""``sweep``: a sweep file (or spec) run into a folder, its table as a pandas DataFrame.

The same steps as ``twin sweep``: the spec is expanded and every run's scenario validated
before any work, the folder claimed, the runs executed on local processes or a Dask cluster,
``results.csv``, ``sweep.json`` and ``report.md`` written. A law given as a Python object in
``set`` travels to the workers by value (``twin.law.session``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twin.law.session import export_laws, install_laws
from twin.scenario import Scenario

if TYPE_CHECKING:
    import pandas as pd

    from twin.api.run_results import Run
    from twin.sweeps.intervals import Rate
    from twin.sweeps.spec import RunSpec, SweepSpec


@dataclass(frozen=True)
class SweepResult:
    """A finished (or interrupted) sweep: ``table`` (one row per run, ``results.csv``),
    ``summary`` (``sweep.json``: counts and rates with their 95 % intervals), ``out``."""

    table: pd.DataFrame = field(repr=False)
    summary: Mapping[str, Any] = field(repr=False)
    out: Path
    spec: SweepSpec = field(repr=False)
    runs: tuple[RunSpec, ...] = field(repr=False)
    rows: tuple[Mapping[str, Any], ...] = field(repr=False, default=())
    interrupted: bool = False

    def rate(self, what: str = "breach") -> Rate:
        """A rate over the sweep's finished runs with its count and 95 % Wilson interval:
        "breach" (entered the safety circle r_s) or "converged" (settled onto C_d).
        ``rate.text()`` reads "3/12 = 25 % (95 % CI 9-53 %)"."""
        from twin.errors import ScenarioError
        from twin.sweeps.report import breach_rate, convergence_rate

        rates = {"breach": breach_rate, "converged": convergence_rate}
        if what not in rates:
            raise ScenarioError("what", what, f"must be one of {', '.join(rates)}")
        return rates[what](self.rows)

    def __repr__(self) -> str:
        return f"SweepResult({self.spec.name!r}, runs={len(self.table)}, out={str(self.out)!r})"

    def report(self) -> str:
        """``report.md``: the finding, the counts with their intervals, the figures' names."""
        return (self.out / "report.md").read_text(encoding="utf-8")

    def _repr_markdown_(self) -> str:
        return self.report()

    def scenario_of(self, index: int) -> Scenario:
        """The scenario run ``index`` ran (the base file with its overrides and seed)."""
        from twin.scenario import load_scenario

        run = self.runs[index]
        return load_scenario(run.base, run.override_map())

    def rerun(self, index: int, out: str | Path | None = None, record: bool = False) -> Run:
        """Run ``index`` again (the same numbers: a row depends only on its run)."""
        from twin.api.run_results import run

        return run(self.scenario_of(index), out=out, record=record)

    def show(self, index: int = 0, width: int = 1000, height: int = 640) -> Any:
        """The rerun viewer inline, on run ``index`` (re-run and recorded into
        ``out/shown/<index>/`` the first time)."""
        folder = self.out / "shown" / str(index)
        if (folder / "run.rrd").exists():
            from twin.api.run_results import load_run

            return load_run(folder).show(width, height)
        return self.rerun(index, out=folder, record=True).show(width, height)


def run_with_session_laws(laws: bytes, fn: Callable[[RunSpec], Any], run: RunSpec) -> Any:
    """A sweep worker's run with the parent's session laws registered first."""
    install_laws(laws)
    return fn(run)


def sweep(spec_or_path: SweepSpec | str | Path, out: str | Path | None = None,
          workers: int | None = None, scheduler: str | None = None, progress: bool = True,
          set: Mapping[str, Any] | None = None,
          overwrite: bool = False, resume: bool = False, record: bool = False,
          note: Callable[[str], None] | None = None) -> SweepResult:
    """Run a sweep and return its table: the very steps of ``twin sweep`` (which calls this).

    Args:
        spec_or_path: a sweep file (``docs/sweeps.md``) or a parsed ``SweepSpec``.
        out: the sweep folder (default ``logs/sweeps/<name>/``).
        workers: local worker processes (default: the machine's cores).
        scheduler: a Dask scheduler address ("tcp://host:8786"), instead of local processes.
        progress: a progress bar (tqdm: in a notebook its widget, else the terminal).
        set: dotted keys fixed for every run, added to the file's ``[set]``; a function or class
            in ``controller.law`` is sent to the workers by value; None removes a key.
        overwrite: replace a sweep folder an earlier sweep wrote (as ``--overwrite``).
        resume: continue the sweep in ``out`` (as ``--resume``).
        record: write every run's folder under ``out/runs/``.
        note: called with each note for the user (a stale compiled loop, a resumed folder's
            differences, a sample of checks on a very large sweep); default: printed on stderr.

    Returns:
        The ``SweepResult``; ``interrupted`` is true after Ctrl-C or SIGTERM (the table holds
        every finished run; ``resume=True`` continues it).

    Raises:
        SweepError / ScenarioError / RunFolderError: naming the key, value and rule, before any
        run.
    """
    from twin.errors import SweepError, SweepInterruptedError
    from twin.sweeps.execute import make_executor, run_sweep
    from twin.sweeps.expand import check_note
    from twin.sweeps.spec import check_runs, expand, load_sweep

    tell = note or _print_note
    if resume and overwrite:
        raise SweepError("overwrite", True, "cannot go with resume (it would remove the runs to "
                         "resume)")
    spec = spec_or_path if not isinstance(spec_or_path, (str, Path)) else load_sweep(spec_or_path)
    for text in spec.notes:
        tell(text)
    spec = _with_set(spec, set or {})
    runs = expand(spec)
    _note_a_stale_compiled_loop(check_runs(spec, runs), tell)
    for text in filter(None, [check_note(spec, runs)]):
        tell(text)
    folder, table = _claim(spec, runs, out, overwrite, resume, tell)
    if scheduler and workers is not None:
        tell("workers is ignored with a scheduler")
    executor = make_executor(workers, scheduler)
    before = len(table.done)
    bar = _Bar(len(runs), before, progress)
    wall_s, interrupted = None, False
    try:
        wall_s = run_sweep(runs, table, executor, _run_function(folder if record else None),
                           on_row=lambda _row, p: bar(p))
    except SweepInterruptedError:
        interrupted = True
    finally:
        bar.close()
    return _finish(spec, runs, folder, table, executor, before, wall_s, interrupted)


def _print_note(text: str) -> None:
    import sys

    print(f"twin sweep: note: {text}", file=sys.stderr)


def _note_a_stale_compiled_loop(first: Scenario | None, tell: Callable[[str], None]) -> None:
    """A note when the runs will take the Python loop because the compiled one is stale."""
    from twin.sim.engine import engine_choice

    if first is not None:
        choice = engine_choice(first, "auto")
        if choice.stale:
            tell(f"running the Python loop: {choice.reason}")


def _run_function(record_dir: Path | None) -> Callable[[RunSpec], Any]:
    """What each worker runs: the run (recorded under ``record_dir/runs`` when given), with
    this session's law objects registered first."""
    from twin.sweeps.execute import execute_run

    fn: Callable[[RunSpec], Any] = execute_run
    if record_dir is not None:
        fn = functools.partial(execute_run, record_dir=str(record_dir / "runs"))
    return functools.partial(run_with_session_laws, export_laws(), fn)


def _with_set(spec: SweepSpec, changes: Mapping[str, Any]) -> SweepSpec:
    from twin.scenario.validate import scenario_overrides

    if not changes:
        return spec
    extra = scenario_overrides(changes)
    fixed = tuple((k, v) for k, v in spec.fixed if k not in extra)
    return dataclasses.replace(spec, fixed=fixed + tuple(extra.items()))


def sweep_outputs(spec: SweepSpec, out_dir: Path) -> tuple[str, ...]:
    """What this sweep writes into ``out_dir``: ``SWEEP_OUTPUTS``, less the copy of the sweep
    file when the sweep file is that copy (``twin sweep d/sweep.toml --out d``)."""
    from twin.sweeps.identity import SWEEP_OUTPUTS

    target = out_dir / "sweep.toml"
    if target.exists() and target.samefile(spec.path):
        return tuple(name for name in SWEEP_OUTPUTS if name != "sweep.toml")
    return SWEEP_OUTPUTS


def _claim(spec: SweepSpec, runs: tuple[RunSpec, ...], out: str | Path | None, overwrite: bool,
           resume: bool, tell: Callable[[str], None]) -> tuple[Path, Any]:
    """The sweep folder claimed (inputs never removed), its table opened and checked against
    the runs, its identity and the sweep file's copy written."""
    import shutil

    from twin.paths import LOGS_DIR
    from twin.recording.folder_claim import claim_folder
    from twin.sweeps.identity import IDENTITY_NAME, check_identity, write_identity
    from twin.sweeps.table import ResultsTable, columns_for

    folder = Path(out) if out is not None else LOGS_DIR / "sweeps" / spec.name
    claim_folder(folder, sweep_outputs(spec, folder), overwrite=overwrite, resume=resume,
                 command="twin sweep", inputs=(spec.path, spec.base),
                 hint="pass --resume to continue the sweep in it, --overwrite to replace it, "
                 "or choose another folder")
    if resume:
        for text in filter(None, [check_identity(folder, spec)]):
            tell(text)
    table = ResultsTable.open(folder / "results.csv", columns_for(spec), resume=resume)
    table.verify(runs)
    if not (folder / IDENTITY_NAME).exists():
        write_identity(folder, spec)
    copy = folder / "sweep.toml"
    if spec.path.exists() and not (copy.exists() and copy.samefile(spec.path)):
        shutil.copyfile(spec.path, copy)
    return folder, table


class _Bar:
    """tqdm over the sweep's runs (resumed rows counted as done), closed once; off where the
    terminal is not one (a CI log), a widget in a notebook."""

    def __init__(self, total: int, done: int, enabled: bool) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, initial=done, unit="run", disable=None if enabled else True,
                        desc="sweep", dynamic_ncols=True, leave=False)

    def __call__(self, progress: Any) -> None:
        self.bar.update(progress.done - self.bar.n)
        self.bar.set_postfix(failed=progress.failed, breached=progress.breached, refresh=False)

    def close(self) -> None:
        self.bar.close()


def _finish(spec: SweepSpec, runs: tuple[RunSpec, ...], folder: Path, table: Any, executor: Any,
            before: int, wall_s: float | None, interrupted: bool) -> SweepResult:
    import pandas as pd

    from twin.sweeps.execute import execution_record
    from twin.sweeps.report import write_report

    rows = table.rows()
    execution = execution_record(executor, before, len(rows), wall_s)
    summary = write_report(folder, spec, runs, rows, execution)
    frame = pd.read_csv(folder / "results.csv")
    return SweepResult(frame, summary, folder, spec, tuple(runs), tuple(rows), interrupted)
