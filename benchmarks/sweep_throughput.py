"""Sweep throughput [runs/s] with 1 and 2 local workers on short paper runs, and the speed-up.

    .venv/bin/python benchmarks/sweep_throughput.py            # 60 runs of 60 s, 1 and 2 workers
    .venv/bin/python benchmarks/sweep_throughput.py --runs 40 --duration 30
    .venv/bin/python benchmarks/sweep_throughput.py --full     # 1000 paper runs of 150 s

Each measurement is a complete sweep into a fresh temporary folder (worker start-up included), of
the paper's scenario from random initial conditions over Theta and beyond. The tables of the 1- and
2-worker sweeps are compared byte for byte. The machine's 1-minute load average is printed before
and after, and the CPU time per run and the cores actually used: on a shared machine other
processes take cores, which lowers runs/s but not the CPU time per run.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from twin.paths import DEFAULT_SCENARIO, SCENARIOS_DIR
from twin.sweeps.execute import make_executor, run_sweep
from twin.sweeps.spec import check_runs, expand, load_sweep
from twin.sweeps.table import ResultsTable, columns_for

SWEEP = """base = "{base}"
runs = {runs}
seed = 2024
[set]
duration_s = {duration}
[random]
"robot.range_m" = [0.45, 2.2]
"robot.bearing_deg" = [2.0, 178.0]
"""


def cpu_s() -> float:
    """CPU time of this process and its finished children [s]."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def measure(sweep: Path, workers: int, out: Path) -> tuple[float, float, int, bytes]:
    """One complete sweep; returns (wall time [s], CPU time [s], runs, results.csv bytes)."""
    spec = load_sweep(sweep)
    runs = expand(spec)
    check_runs(spec, runs)
    table = ResultsTable.open(out / "results.csv", columns_for(spec), resume=False)
    start, cpu_start = time.perf_counter(), cpu_s()
    run_sweep(runs, table, make_executor(workers))
    wall, cpu = time.perf_counter() - start, cpu_s() - cpu_start
    return wall, cpu, len(runs), table.path.read_bytes()


def load() -> str:
    return f"{os.getloadavg()[0]:.2f}"


def throughput(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        sweep = Path(tmp) / "bench.toml"
        text = SWEEP.format(base=DEFAULT_SCENARIO, runs=args.runs, duration=args.duration)
        sweep.write_text(text)
        print(f"{args.runs} paper runs of {args.duration:g} s; load average {load()}")
        results = {}
        for workers in (1, 2):
            wall, cpu, count, table = measure(sweep, workers, Path(tmp) / f"w{workers}")
            results[workers] = (count / wall, table, cpu / count)
            print(f"  {workers} worker{'s' if workers > 1 else ' '}: {count / wall:7.3f} runs/s "
                  f"({wall:.1f} s wall; {cpu / count:.3f} CPU s per run; "
                  f"{cpu / wall:.2f} cores used)")
        speedup = results[2][0] / results[1][0]
        identical = results[1][1] == results[2][1]
        efficiency = results[1][2] / results[2][2]
        print(f"  speed-up 2/1 workers: {speedup:.2f} (target >= 1.8); "
              f"identical results.csv: {identical}; load average {load()}")
        print(f"  CPU per run serial / pooled: {efficiency:.3f} "
              f"(speed-up with two free cores: about {2 * efficiency:.2f})")
    return 0 if identical else 1


def full(args: argparse.Namespace) -> int:
    sweep = SCENARIOS_DIR / "sweeps" / "paper_theta_lab.toml"
    with tempfile.TemporaryDirectory() as tmp:
        workers = os.cpu_count() or 1
        print(f"{sweep.name}: load average {load()}, {workers} workers")
        wall, _, count, _ = measure(sweep, workers, Path(tmp))
        print(f"  {count} runs in {wall / 60:.1f} min ({count / wall:.2f} runs/s; "
              f"target < 15 min); load average {load()}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=60, help="runs per measurement")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated time per run [s]")
    parser.add_argument("--full", action="store_true", help="time scenarios/sweeps/paper_theta_lab")
    args = parser.parse_args(argv)
    return full(args) if args.full else throughput(args)


if __name__ == "__main__":
    sys.exit(main())
