"""Simulated lab recordings, offline and fast: the twin's MuJoCo robot with hidden values driven
by a wheel command sequence at 50 Hz, observed as ``twin lab`` would log it.

Not a test module: the fit tests import it. ``simulated_run`` returns a ``LabRun`` in memory
(no files, no real time): commands applied on the first physics step at or after send +
``link_s`` (as the twin's command link), ``E`` readings the dsPic's register
(``twin.robot.dspic.DsPicSpeedCounter``, its latch phase drawn per recording) read at a random
instant of each round trip, MoCap
frames at 100 Hz with Gaussian noise (``noise_m`` position, ``noise_rad`` yaw), QTM-like
timestamps and a constant arrival delay ``mocap_s``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from twin.fit.lab_run import LabRun
from twin.paths import DEFAULT_SCENARIO
from twin.robot.dspic import PERIOD_S, DsPicSpeedCounter
from twin.robot.hardware import SPEED_UNIT_MPS
from twin.robot.physics import KheperaPhysics
from twin.robot.robot_model import RobotModel
from twin.scenario import load_scenario, scenario_to_dict

DT = 0.002
TICK_S = 0.02
FRAME_S = 0.01


def commands(duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) wheel commands [units] at TICK_S: a forward speed and a turn rate that step to a
    new random value every 0.4-0.8 s (the step responses are what pin the latency down)."""
    n = int(duration_s / TICK_S)
    out = np.zeros((n, 2))
    i = 0
    while i < n:
        hold = int(rng.uniform(0.4, 0.8) / TICK_S)
        v, w = rng.uniform(0.15, 0.45), rng.uniform(-2.0, 2.0)
        out[i:i + hold] = [(v - 0.0527 * w) / SPEED_UNIT_MPS, (v + 0.0527 * w) / SPEED_UNIT_MPS]
        i += hold
    return np.rint(out)


def simulated_run(seed: int, duration_s: float = 6.0, link_s: float = 0.04,
                  radius_m: float = 0.0206, track_m: float = 0.1054, motor_s: float = 0.00221275,
                  mocap_s: float = 0.006, noise_m: float = 3e-4, noise_rad: float = 3e-3,
                  ) -> LabRun:
    """One simulated recording (see the module docstring); ``seed`` sets the commands, the
    noise and the round trips."""
    rng = np.random.default_rng(seed)
    model = RobotModel(wheel_radius_m=radius_m, axle_track_m=track_m,
                       motor_time_constant_s=motor_s)
    physics = KheperaPhysics(DT, robot_model=model)
    physics.reset(0.0, 0.0, 0.0, 0.0)
    units = commands(duration_s, rng)
    send = 0.5 + TICK_S * np.arange(len(units)) + rng.uniform(0, 5e-4, len(units))
    effect = np.ceil((send + link_s) / DT - 1e-9) * DT
    counter = DsPicSpeedCounter(rng.uniform(0.0, 0.999 * PERIOD_S))  # the dsPic's own clock
    rtt = 4e-4 + rng.exponential(1e-4, len(units))
    reading_at = send + rtt * rng.uniform(0, 1, len(units))
    steps = int((send[-1] + 0.5) / DT)
    frames, readings = [], []
    next_command, next_reading = 0, 0
    for k in range(steps):
        t = k * DT
        while next_command < len(units) and effect[next_command] <= t + 1e-12:
            left, right = units[next_command] * SPEED_UNIT_MPS
            physics.set_wheel_speeds(left, right)
            next_command += 1
        counter.observe(t, *physics.wheel_speeds())
        while next_reading < len(units) and reading_at[next_reading] <= t + 1e-12:
            readings.append(counter.read(reading_at[next_reading]))  # observed up to t
            next_reading += 1
        if k % round(FRAME_S / DT) == 0:
            frames.append((t, *physics.pose()))
        physics.step(1)
    frames_a = np.array(frames)
    noise = rng.normal(0.0, 1.0, (len(frames_a), 3)) * [noise_m, noise_m, noise_rad]
    readings_a = np.array(readings, dtype=float).reshape(-1, 2)
    m = len(readings_a)
    raw = scenario_to_dict(load_scenario(DEFAULT_SCENARIO))
    return LabRun(
        path=Path(f"simulated-{seed}"), raw_scenario=raw,
        command_send_s=send, command_left_mps=units[:, 0] * SPEED_UNIT_MPS,
        command_right_mps=units[:, 1] * SPEED_UNIT_MPS,
        reading_s=send[:m] + 0.5 * rtt[:m], reading_rtt_s=rtt[:m], reading_send_s=send[:m],
        reading_left_mps=readings_a[:, 0] * SPEED_UNIT_MPS,
        reading_right_mps=readings_a[:, 1] * SPEED_UNIT_MPS,
        frame_recv_s=frames_a[:, 0] + mocap_s, frame_stamp_s=frames_a[:, 0] + 100.0,
        frame_x_m=frames_a[:, 1] + noise[:, 0], frame_y_m=frames_a[:, 2] + noise[:, 1],
        frame_yaw_rad=np.arctan2(np.sin(frames_a[:, 3] + noise[:, 2]),
                                 np.cos(frames_a[:, 3] + noise[:, 2])),
        digest=f"simulated-{seed}",
    )


def truth_link_s(link_s: float) -> float:
    """The latency the replay models for a command applied on the first step at or after
    send + link_s: on average link_s + dt / 2 after the send, which the replay writes as
    link.latency_s + dt / 2: so link.latency_s itself."""
    return link_s


if __name__ == "__main__":  # pragma: no cover - a quick look
    import time

    t0 = time.time()
    run = simulated_run(1)
    print(time.time() - t0, len(run.command_send_s), len(run.reading_s), len(run.frame_x_m),
          math.degrees(run.frame_yaw_rad[-1]))


def write_lab_folder(run: LabRun, folder: Path) -> Path:
    """``run`` as the folder ``twin lab`` writes: scenario.toml, ticks.csv, wheels.csv,
    frames.csv (the columns of ``twin.lab.lab_log``)."""
    import tomli_w

    from twin.lab.lab_log import FRAME_COLUMNS, TICK_COLUMNS, WHEEL_COLUMNS

    folder.mkdir(parents=True, exist_ok=True)
    raw = {k: v for k, v in run.raw_scenario.items() if v is not None}
    (folder / "scenario.toml").write_text(tomli_w.dumps(_no_none(raw)), encoding="utf-8")
    unit = SPEED_UNIT_MPS
    ticks = [(k, s, -1, "", "", f"{s:.9g}", round(left / unit), round(right / unit))
             for k, (s, left, right) in enumerate(zip(run.command_send_s, run.command_left_mps,
                                                      run.command_right_mps, strict=True))]
    wheels = [(f"{s:.9g}", f"{s + r:.9g}", round(left / unit), round(right / unit))
              for s, r, left, right in zip(run.reading_send_s, run.reading_rtt_s,
                                           run.reading_left_mps, run.reading_right_mps,
                                           strict=True)]
    frames = [(f"{recv:.9g}", n, f"{stamp:.9g}", f"{x:.9g}", f"{y:.9g}", "0.058", "0", "0",
               f"{yaw:.9g}", 1)
              for n, (recv, stamp, x, y, yaw) in enumerate(zip(
                  run.frame_recv_s, run.frame_stamp_s, run.frame_x_m, run.frame_y_m,
                  run.frame_yaw_rad, strict=True))]
    for name, columns, rows in (("ticks.csv", TICK_COLUMNS, ticks),
                                ("wheels.csv", WHEEL_COLUMNS, wheels),
                                ("frames.csv", FRAME_COLUMNS, frames)):
        lines = [",".join(columns), *(",".join(str(v) for v in row) for row in rows)]
        (folder / name).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder


def _no_none(value):
    if isinstance(value, dict):
        return {k: _no_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_no_none(v) for v in value]
    return value
