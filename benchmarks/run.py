"""The speed table: every line a whole process, measured in this one invocation.

    python benchmarks/run.py [--repeats 5] [--quick] [--only TEXT] [--json FILE]

Lines, each the median wall time of ``--repeats`` runs taken in alternating order (round-robin,
so a noisy moment hits every line alike), with the peak resident memory of the whole process tree:

- bare MuJoCo stepping of ``models/khepera4/scene.xml`` for 150 s and 600 s at 2 ms, driving a
  constant circle: the floor every ratio is taken against;
- the same stepping replaying the paper run's own wheel commands at their instants (600 s): the
  physics the twin cannot avoid, since a changing command costs the solver extra iterations;
- the twin's paper run (``twin run``) without and with recording, 150 s and 600 s, and 600 s with
  the Python loop (``--engine python``) beside the compiled one;
- a sweep of 64 paper runs with 1 and 2 worker processes (each run on the compiled loop);
- ratios: each twin line against the bare floor for the same simulated time.

``cpu s`` is user + system time of the whole process tree (the recorder child included), so a
line that uses the second core shows it. The package's bytecode is compiled first, as an install
would (this environment may set PYTHONDONTWRITEBYTECODE, and compiling ~40 modules from source
costs every process ~50 ms).

Numbers depend on the machine and on what else it runs; read them as a table, not as a test.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "models" / "khepera4" / "scene.xml"
PAPER = ROOT / "scenarios" / "paper_multi_entry.toml"
PY = sys.executable

BARE = """
import sys, mujoco
m = mujoco.MjModel.from_xml_path(sys.argv[1]); d = mujoco.MjData(m)
mujoco.mj_resetDataKeyframe(m, d, 0)
d.ctrl[:] = [0.6315 / 0.021, 0.5685 / 0.021]   # the paper's circle, V = 0.6 m/s, Omega = -0.6 rad/s
mujoco.mj_step(m, d, int(round(float(sys.argv[2]) / m.opt.timestep)))
"""


REPLAY = """
import sys, mujoco, numpy as np
m = mujoco.MjModel.from_xml_path(sys.argv[1]); d = mujoco.MjData(m)
plan = np.load(sys.argv[2])
mujoco.mj_resetDataKeyframe(m, d, 0)
d.qpos[:], d.qvel[:], d.ctrl[:] = plan["qpos0"], plan["qvel0"], plan["ctrl0"]
mujoco.mj_forward(m, d)
a, b = plan["actuators"].tolist()
for n, (left, right) in zip(plan["nsteps"].tolist(), plan["rates"].tolist()):
    if n:
        mujoco.mj_step(m, d, n)
    d.ctrl[a], d.ctrl[b] = left, right
mujoco.mj_step(m, d, int(plan["tail"]))
"""


def replay_plan(path: Path, duration_s: float) -> None:
    """The paper run's wheel commands as (steps before each, wheel rates) for ``REPLAY``."""
    sys.path.insert(0, str(ROOT))
    from twin.robot.drive import due_ns
    from twin.robot.physics import KheperaPhysics
    from twin.scenario import load_scenario
    from twin.sim.loop import run_scenario
    from twin.units import NS_PER_S

    scenario = load_scenario(PAPER, {"duration_s": duration_s})
    trace = run_scenario(scenario).trace.view()
    physics = KheperaPhysics(scenario.physics.timestep_s)
    r = scenario.robot
    physics.reset(r.x_m, r.y_m, r.heading_rad, r.speed_mps)
    step_ns = scenario.physics.timestep_ns
    due = np.maximum.accumulate(
        due_ns(trace["t_ns"], round(scenario.link.latency_s * NS_PER_S), step_ns)
    )
    grid = due // step_ns
    left = trace["wheel_left_cmd_mps"] / physics.wheel_radius_m
    right = trace["wheel_right_cmd_mps"] / physics.wheel_radius_m
    np.savez(
        path,
        nsteps=np.diff(grid, prepend=0),
        rates=np.column_stack((left, right)),
        tail=max(0, scenario.duration_ns // step_ns - int(grid[-1])),
        qpos0=physics.data.qpos.copy(),
        qvel0=physics.data.qvel.copy(),
        ctrl0=physics.data.ctrl.copy(),
        actuators=np.asarray(physics._actuators),
    )


@dataclass
class Line:
    """One benchmark line: a command, the simulated seconds it covers, and its samples."""

    name: str
    command: list[str]
    sim_s: float
    floor: str | None = None
    walls: list[float] = field(default_factory=list)
    cpus: list[float] = field(default_factory=list)
    peaks_mb: list[float] = field(default_factory=list)
    error: str | None = None


def _tree_rss_kb(root_pid: int) -> int:
    """Resident memory of a process and all its descendants [kB], from /proc."""
    parents: dict[int, int] = {}
    rss: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/status") as status:
                fields = dict(line.split(":", 1) for line in status if ":" in line)
        except OSError:
            continue
        pid = int(entry)
        parents[pid] = int(fields.get("PPid", "0").strip())
        rss[pid] = int(fields.get("VmRSS", "0 kB").split()[0]) if "VmRSS" in fields else 0
    total, stack = 0, [root_pid]
    while stack:
        pid = stack.pop()
        total += rss.get(pid, 0)
        stack.extend(child for child, parent in parents.items() if parent == pid)
    return total


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def measure(command: list[str]) -> tuple[float, float, float]:
    """Whole-process wall time [s], CPU time of the process tree [s] and peak tree RSS [MB]."""
    cpu_start = _children_cpu_s()
    start = time.perf_counter()
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak = 0
    stop = threading.Event()

    def sample() -> None:
        nonlocal peak
        while not stop.is_set():
            peak = max(peak, _tree_rss_kb(proc.pid))
            stop.wait(0.05)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, stderr = proc.communicate()
    wall = time.perf_counter() - start
    stop.set()
    sampler.join()
    if proc.returncode not in (0, 1):
        raise RuntimeError(stderr.decode(errors="replace").strip().splitlines()[-1:] or "failed")
    return wall, _children_cpu_s() - cpu_start, peak / 1024


def lines(workdir: Path, quick: bool) -> list[Line]:
    long_s = 150.0 if quick else 600.0
    twin = [PY, "-m", "twin.cli", "run", str(PAPER), "--no-expect", "--quiet"]
    sweep = [PY, "-m", "twin.cli", "sweep", str(ROOT / "benchmarks" / "sweep64.toml")]
    out = [
        Line("bare mj_step 150 s", [PY, "-c", BARE, str(SCENE), "150"], 150.0),
        Line(f"bare mj_step {long_s:g} s", [PY, "-c", BARE, str(SCENE), str(long_s)], long_s),
        Line(f"bare mj_step {long_s:g} s, the run's commands",
             [PY, "-c", REPLAY, str(SCENE), str(workdir / "replay.npz")], long_s,
             f"bare mj_step {long_s:g} s"),
        Line("twin run 150 s, no recording",
             [*twin, "--no-record", "--out", str(workdir / "a")], 150.0, "bare mj_step 150 s"),
        Line("twin run 150 s, recording", [*twin, "--out", str(workdir / "b")], 150.0,
             "bare mj_step 150 s"),
        Line(f"twin run {long_s:g} s, no recording",
             [*twin, "--no-record", "--set", f"duration_s={long_s}", "--out", str(workdir / "c")],
             long_s, f"bare mj_step {long_s:g} s"),
        Line(f"twin run {long_s:g} s, recording",
             [*twin, "--set", f"duration_s={long_s}", "--out", str(workdir / "d")],
             long_s, f"bare mj_step {long_s:g} s"),
        Line(f"twin run {long_s:g} s, no recording, Python loop",
             [*twin, "--no-record", "--engine", "python", "--set", f"duration_s={long_s}",
              "--out", str(workdir / "e")], long_s, f"bare mj_step {long_s:g} s"),
    ]
    if not quick:
        for workers in (1, 2):
            out.append(Line(f"sweep 64 x 150 s, {workers} worker(s)",
                            [*sweep, "--workers", str(workers), "--executor", "process",
                             "--out", str(workdir / f"s{workers}")], 64 * 150.0))
    return out


def run(repeats: int, quick: bool, only: str | None = None) -> list[Line]:
    subprocess.run([PY, "-m", "compileall", "-q", str(ROOT / "twin")], check=True)
    with tempfile.TemporaryDirectory(prefix="twin-bench-") as tmp:
        replay_plan(Path(tmp) / "replay.npz", 150.0 if quick else 600.0)
        table = lines(Path(tmp), quick)
        if only:
            table = [line for line in table if only in line.name or line.name.startswith("bare")]
        for _ in range(repeats):
            for line in table:
                if line.error:
                    continue
                try:
                    wall, cpu, peak = measure(line.command)
                except RuntimeError as error:
                    line.error = str(error)
                    continue
                line.walls.append(wall)
                line.cpus.append(cpu)
                line.peaks_mb.append(peak)
                for sub in Path(tmp).iterdir():  # keep the disk clean between repeats
                    if sub.is_dir():
                        subprocess.run(["rm", "-rf", str(sub)], check=False)
        return table


def report(table: list[Line]) -> list[dict]:
    by_name = {line.name: line for line in table}
    rows = []
    for line in table:
        if line.error or not line.walls:
            rows.append({"name": line.name, "error": line.error})
            continue
        wall = statistics.median(line.walls)
        row = {"name": line.name, "wall_s": wall, "wall_min_s": min(line.walls),
               "walls_s": line.walls,
               "cpu_s": statistics.median(line.cpus), "sim_s_per_wall_s": line.sim_s / wall,
               "peak_mb": max(line.peaks_mb), "samples": len(line.walls)}
        floor = by_name.get(line.floor) if line.floor else None
        if floor and floor.walls:
            row["ratio_to_floor"] = wall / statistics.median(floor.walls)
            row["ratio_of_minima"] = min(line.walls) / min(floor.walls)
            paired = [a / b for a, b in zip(line.walls, floor.walls, strict=False)]
            row["paired_ratio"] = statistics.median(paired)  # same round: same machine state
        rows.append(row)
    return rows


def print_table(rows: list[dict]) -> None:
    """Median wall time; its ratio to the floor's median, of the fastest samples, and the median
    of the ratios within each round (the floor ran just before); CPU; memory."""
    print(f"{'line':44s} {'wall s':>8s} {'sim s/s':>8s} {'x floor':>8s} {'x (min)':>8s} "
          f"{'x paired':>8s} {'cpu s':>7s} {'peak MB':>8s}")
    for row in rows:
        if "error" in row:
            print(f"{row['name']:44s} n/a ({row['error']})")
            continue
        ratio = f"{row['ratio_to_floor']:.2f}" if "ratio_to_floor" in row else ""
        ratio_min = f"{row['ratio_of_minima']:.2f}" if "ratio_of_minima" in row else ""
        paired = f"{row['paired_ratio']:.2f}" if "paired_ratio" in row else ""
        print(f"{row['name']:44s} {row['wall_s']:8.3f} {row['sim_s_per_wall_s']:8.0f} "
              f"{ratio:>8s} {ratio_min:>8s} {paired:>8s} {row['cpu_s']:7.2f} "
              f"{row['peak_mb']:8.0f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="150 s lines only, no sweeps")
    parser.add_argument("--json", type=Path, help="also write the table as JSON")
    parser.add_argument("--only", metavar="TEXT",
                        help="only the lines whose name contains TEXT (and the bare floors)")
    args = parser.parse_args()
    rows = report(run(args.repeats, args.quick, args.only))
    print_table(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
