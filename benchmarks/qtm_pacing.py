"""Pacing of ``twin serve``'s QTM stream over 10 s from connect, before and after the clock starts.

    .venv/bin/python benchmarks/qtm_pacing.py                 # 10 s, the clock starts at 5 s
    .venv/bin/python benchmarks/qtm_pacing.py --seconds 20 --start-at 8

A real ``twin serve`` process (default scenario, 100 Hz MoCap, clock started by the first wheel
command) is streamed by the stock ``qtm_rt`` client (``StreamFrames AllFrames 6D``). At
``--start-at`` a robot client sends ``D,300,300``. Printed: the arrival rate [Hz] over the whole
window and before / after the start, whether the frame numbers are consecutive, the set of
timestamp steps [us], the longest gap between arrivals [ms], and the 1-minute load average
(other processes on a shared machine delay wake-ups, which the absolute deadlines absorb).
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import os
import re
import subprocess
import sys
import time

import qtm_rt

from twin.lab.robot_client import RobotClient

READY = re.compile(r"ready qtm=\S+:(\d+) robot=\S+:(\d+)")


def _rate(times: list[float]) -> float:
    return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else float("nan")


async def measure(qtm_port: int, robot_port: int, seconds: float, start_at: float):
    connection = await qtm_rt.connect("127.0.0.1", qtm_port)
    got: list[tuple[float, object]] = []
    await connection.stream_frames(components=["6d"],
                                   on_packet=lambda p: got.append((time.monotonic(), p)))
    t0 = time.monotonic()
    await asyncio.sleep(start_at)
    robot = await RobotClient.connect("127.0.0.1", robot_port)
    await robot.set_speeds(300, 300)
    started = time.monotonic()
    await asyncio.sleep(max(0.0, t0 + seconds - time.monotonic()))
    await robot.close()
    connection.disconnect()
    return got, started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--start-at", type=float, default=5.0)
    args = parser.parse_args()
    argv = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())",
            "serve", "--set", f"duration_s={args.seconds + 5:g}", "--qtm-port", "0",
            "--robot-port", "0", "--linger-s", "0.2", "--quiet"]
    load_before = os.getloadavg()[0]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        match = READY.search(process.stdout.readline())
        got, started = asyncio.run(measure(int(match[1]), int(match[2]), args.seconds,
                                           args.start_at))
    finally:
        process.send_signal(2)
        process.wait(timeout=20)
    times = [t for t, _ in got]
    numbers = [p.framenumber for _, p in got]
    steps = sorted({b.timestamp - a.timestamp for (_, a), (_, b) in itertools.pairwise(got)})
    gaps = [b - a for a, b in itertools.pairwise(times)]
    before = [t for t in times if t < started]
    after = [t for t in times if t >= started + 0.05]
    print(f"frames {len(got)} over {times[-1] - times[0]:.3f} s: {_rate(times):.3f} Hz "
          f"(before the start {_rate(before):.3f} Hz, after {_rate(after):.3f} Hz)")
    print(f"frame numbers consecutive: {numbers == list(range(numbers[0], numbers[0] + len(got)))}"
          f" ({numbers[0]} .. {numbers[-1]}); timestamp steps [us]: {steps}")
    print(f"longest gap {1000 * max(gaps):.1f} ms; load average {load_before:.2f} -> "
          f"{os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
