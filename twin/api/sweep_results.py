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
          overwrite: bool = False, resume: bool = False, record: bool = False) -> SweepResult:
    """Run a sweep as ``twin sweep`` does and return its table.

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

    Raises:
        SweepError / ScenarioError: naming the key, value and rule, before any run.
    """
    from twin.errors import SweepInterruptedError
    from twin.sweeps.execute import execute_run, make_executor, run_sweep
    from twin.sweeps.spec import check_runs, expand, load_sweep

    spec = spec_or_path if not isinstance(spec_or_path, (str, Path)) else load_sweep(spec_or_path)
    spec = _with_set(spec, set or {})
    runs = expand(spec)
    check_runs(spec, runs)
    folder, table = _claim(spec, runs, out, overwrite, resume)
    fn: Callable[[RunSpec], Any] = execute_run
    if record:
        fn = functools.partial(execute_run, record_dir=str(folder / "runs"))
    fn = functools.partial(run_with_session_laws, export_laws(), fn)
    executor = make_executor(workers, scheduler)
    before = len(table.done)
    bar = _Bar(len(runs), before, progress)
    wall_s = None
    try:
        wall_s = run_sweep(runs, table, executor, fn, on_row=lambda _row, p: bar(p))
    except SweepInterruptedError:
        pass
    finally:
        bar.close()
    return _finish(spec, runs, folder, table, executor, before, wall_s)


def _with_set(spec: SweepSpec, changes: Mapping[str, Any]) -> SweepSpec:
    from twin.scenario.validate import scenario_overrides

    if not changes:
        return spec
    extra = scenario_overrides(changes)
    fixed = tuple((k, v) for k, v in spec.fixed if k not in extra)
    return dataclasses.replace(spec, fixed=fixed + tuple(extra.items()))


def _claim(spec: SweepSpec, runs: tuple[RunSpec, ...], out: str | Path | None, overwrite: bool,
           resume: bool) -> tuple[Path, Any]:
    import shutil

    from twin.errors import SweepError
    from twin.paths import LOGS_DIR
    from twin.recording.folder_claim import claim_folder
    from twin.sweeps.identity import IDENTITY_NAME, SWEEP_OUTPUTS, check_identity, write_identity
    from twin.sweeps.table import ResultsTable, columns_for

    if resume and overwrite:
        raise SweepError("overwrite", True, "cannot go with resume")
    folder = Path(out) if out is not None else LOGS_DIR / "sweeps" / spec.name
    claim_folder(folder, SWEEP_OUTPUTS, overwrite=overwrite, resume=resume,
                 hint="pass resume=True to continue the sweep in it, overwrite=True to replace it")
    if resume:
        check_identity(folder, spec)
    table = ResultsTable.open(folder / "results.csv", columns_for(spec), resume=resume)
    table.verify(runs)
    if not (folder / IDENTITY_NAME).exists():
        write_identity(folder, spec)
    copy = folder / "sweep.toml"
    if spec.path.exists() and not (copy.exists() and copy.samefile(spec.path)):
        shutil.copyfile(spec.path, copy)
    return folder, table


class _Bar:
    """tqdm over the sweep's runs (resumed rows counted as done), closed once."""

    def __init__(self, total: int, done: int, enabled: bool) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, initial=done, unit="run", disable=not enabled,
                        desc="sweep", dynamic_ncols=True)

    def __call__(self, progress: Any) -> None:
        self.bar.update(progress.done - self.bar.n)
        self.bar.set_postfix(failed=progress.failed, breached=progress.breached, refresh=False)

    def close(self) -> None:
        self.bar.close()


def _finish(spec: SweepSpec, runs: tuple[RunSpec, ...], folder: Path, table: Any, executor: Any,
            before: int, wall_s: float | None) -> SweepResult:
    import pandas as pd

    from twin.sweeps.execute import execution_record
    from twin.sweeps.report import write_report

    rows = table.rows()
    execution = execution_record(executor, before, len(rows), wall_s)
    summary = write_report(folder, spec, runs, rows, execution)
    frame = pd.read_csv(folder / "results.csv")
    return SweepResult(frame, summary, folder, spec, tuple(runs), tuple(rows))
