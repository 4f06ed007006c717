"""Many runs of one scenario: sweep files, local or Dask execution, results table, report.

``spec`` (sweep file -> runs), ``table`` (results.csv), ``execute`` (executors, ``run_sweep``),
``report`` (sweep.json, report.md), ``intervals`` (rates with their 95 % intervals), ``plots``
(its PNGs), ``theta`` (the set Theta for plots). ``twin.sweep`` (``twin.api``) runs a sweep
into a folder, with its progress bar (tqdm); ``twin sweep`` calls it.
"""

from twin.sweeps.execute import (
    DaskExecutor,
    ProcessExecutor,
    SerialExecutor,
    execute_run,
    make_executor,
    run_sweep,
)
from twin.sweeps.spec import RunSpec, SweepError, SweepSpec, expand, load_sweep, run_seed
from twin.sweeps.table import ResultsTable, columns_for

__all__ = [
    "DaskExecutor",
    "ProcessExecutor",
    "ResultsTable",
    "RunSpec",
    "SerialExecutor",
    "SweepError",
    "SweepSpec",
    "columns_for",
    "execute_run",
    "expand",
    "load_sweep",
    "make_executor",
    "run_seed",
    "run_sweep",
]
