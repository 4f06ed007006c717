"""The target's motion: where H is at every instant of a run, from ``[target]`` and the seed.

``[target] motion`` is one of:

- ``"still"`` (the paper's case): H = (x_m, y_m) throughout.
- ``"constant_velocity"``: H(t) = H0 + v t, v = ``velocity_mps`` = [vx, vy] [m/s], or given as
  ``speed_mps`` [m/s] and ``heading_deg`` (v = speed (cos psi, sin psi), psi anticlockwise from
  +x): scalars, so a sweep can grid the speed and draw the heading per run.
- ``"waypoints"``: piecewise linear through ``waypoints`` = [[t_s, x_m, y_m], ...] (times strictly
  increasing, the first at t = 0 and at (x_m, y_m)); H holds the last waypoint after its time.
- ``"random_walk"``: a bounded random walk, seeded from the run's seed: speed ``speed_mps`` [m/s]
  and heading psi(t) [rad] (from ``heading_deg``) whose turn rate is redrawn every
  ``turn_interval_s`` uniformly in [-``turn_rate_max_radps``, +``turn_rate_max_radps``] [rad/s];
  psi is integrated exactly (piecewise-constant turn rate), the position on a 1 ms grid by the
  exact arc of each piece (``RANDOM_WALK_STEP_S``) and linearly between grid points.

Every function here is pure (no MuJoCo, no I/O): the offline twin moves a MuJoCo mocap body along
``TargetPath.position``, the QTM stand-in streams it, the recordings draw it, the summary measures
the relative geometry against it, all from the same ``target_path(scenario)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MOTIONS = ("still", "constant_velocity", "waypoints", "random_walk")
"""The ``[target] motion`` kinds."""

RANDOM_WALK_STEP_S = 0.001
"""Grid of a random walk's stored positions [s]: the position between two grid points is
interpolated linearly (error <= speed * step^2 * turn_rate / 8, under 1e-6 m for 1 m/s, 4 rad/s)."""

TARGET_STREAM = 4
"""The child of ``SeedSequence(seed)`` that draws a random walk (``RunGenerators`` uses 0-3)."""

TARGET_NOISE_STREAM = 5
"""The child of ``SeedSequence(seed)`` that draws the MoCap noise on the target body."""


@dataclass(frozen=True)
class TargetPath:
    """H(t) of one run: ``times_s`` (ascending, from 0) and the positions there [m]; linear
    between them and held after the last. A still target is one point."""

    times_s: np.ndarray
    xy_m: np.ndarray

    @property
    def moving(self) -> bool:
        """Whether H ever moves."""
        return bool(np.any(self.xy_m != self.xy_m[0]))

    def position(self, t_s: float) -> tuple[float, float]:
        """H at time ``t_s`` [s] -> (x, y) [m]."""
        x = float(np.interp(t_s, self.times_s, self.xy_m[:, 0]))
        y = float(np.interp(t_s, self.times_s, self.xy_m[:, 1]))
        return x, y

    def positions(self, t_s: np.ndarray) -> np.ndarray:
        """H at each of ``t_s`` [s] -> (n, 2) [m]."""
        t = np.asarray(t_s, dtype=float)
        return np.column_stack([np.interp(t, self.times_s, self.xy_m[:, 0]),
                                np.interp(t, self.times_s, self.xy_m[:, 1])])

    def velocity(self, t_s: float) -> tuple[float, float]:
        """dH/dt at ``t_s`` [m/s] (of the segment holding t; zero after the last point)."""
        times = self.times_s
        if times.size < 2 or t_s >= times[-1]:
            return 0.0, 0.0
        i = int(np.clip(np.searchsorted(times, t_s, side="right") - 1, 0, times.size - 2))
        dt = times[i + 1] - times[i]
        dx, dy = self.xy_m[i + 1] - self.xy_m[i]
        return float(dx / dt), float(dy / dt)


    def velocities(self, t_s: np.ndarray) -> np.ndarray:
        """dH/dt at each of ``t_s`` [s] -> (n, 2) [m/s] (as ``velocity``, vectorised)."""
        t = np.asarray(t_s, dtype=float)
        times = self.times_s
        if times.size < 2:
            return np.zeros((t.size, 2))
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
        rate = np.diff(self.xy_m, axis=0) / np.diff(times)[:, None]
        return np.where((t >= times[-1])[:, None], 0.0, rate[i])


def tracked(scenario) -> bool:
    """Whether the MoCap tracks the target as a body of its own: any ``[target] motion`` but
    "still" (also one that happens not to move, so that a speed sweep's zero point is measured
    the same way as the others). A still target's H is the scenario's, known to the controller."""
    return getattr(scenario.target, "motion", "still") != "still"


def target_noise_rng(seed: int) -> np.random.Generator:
    """The generator of the MoCap's noise on the target body (child ``TARGET_NOISE_STREAM``)."""
    return np.random.default_rng(
        np.random.SeedSequence(seed).spawn(TARGET_NOISE_STREAM + 1)[-1])


def still_path(x_m: float, y_m: float) -> TargetPath:
    """A target that never moves."""
    return TargetPath(np.zeros(1), np.array([[x_m, y_m]], dtype=float))


def constant_velocity_path(x_m: float, y_m: float, vx_mps: float, vy_mps: float,
                           duration_s: float) -> TargetPath:
    """H0 + v t over [0, duration_s]."""
    end = max(float(duration_s), 0.0)
    return TargetPath(np.array([0.0, end]),
                      np.array([[x_m, y_m], [x_m + vx_mps * end, y_m + vy_mps * end]]))


def waypoint_path(waypoints: list[list[float]]) -> TargetPath:
    """Piecewise linear through [t_s, x_m, y_m] rows (validated by ``check_motion``)."""
    table = np.asarray(waypoints, dtype=float)
    return TargetPath(table[:, 0].copy(), table[:, 1:3].copy())


def random_walk_path(x_m: float, y_m: float, heading_rad: float, speed_mps: float,
                     turn_rate_max_radps: float, turn_interval_s: float, duration_s: float,
                     rng: np.random.Generator) -> TargetPath:
    """A bounded random walk (module docstring) over [0, duration_s], drawn from ``rng``."""
    pieces = max(1, math.ceil(duration_s / turn_interval_s))
    rates = rng.uniform(-turn_rate_max_radps, turn_rate_max_radps, pieces)
    n = max(2, math.ceil(duration_s / RANDOM_WALK_STEP_S) + 1)
    t = np.arange(n) * RANDOM_WALK_STEP_S
    omega = rates[np.minimum((t[:-1] / turn_interval_s).astype(np.int64), pieces - 1)]
    psi = np.empty(n)
    psi[0] = heading_rad
    psi[1:] = heading_rad + np.cumsum(omega * RANDOM_WALK_STEP_S)
    dx, dy = _arc_steps(psi[:-1], omega, speed_mps, RANDOM_WALK_STEP_S)
    xy = np.empty((n, 2))
    xy[0] = (x_m, y_m)
    xy[1:, 0] = x_m + np.cumsum(dx)
    xy[1:, 1] = y_m + np.cumsum(dy)
    return TargetPath(t, xy)


def _arc_steps(psi: np.ndarray, omega: np.ndarray, v: float, h: float):
    """The displacement over h of a unicycle at speed v, heading psi, turn rate omega (exact)."""
    small = np.abs(omega * h) < 1e-9
    safe = np.where(small, 1.0, omega)
    dx = np.where(small, v * h * np.cos(psi), v / safe * (np.sin(psi + omega * h) - np.sin(psi)))
    dy = np.where(small, v * h * np.sin(psi), -v / safe * (np.cos(psi + omega * h) - np.cos(psi)))
    return dx, dy


def shared_seed(scenario) -> int:
    """The seed of a run's shared streams (the target's walk and MoCap noise): the scenario's
    ``target_seed`` where it has one (a fleet member's: the fleet's top seed), else ``seed``."""
    seed = getattr(scenario, "target_seed", None)
    return scenario.seed if seed is None else seed


def target_path(scenario) -> TargetPath:
    """The run's ``TargetPath`` from its ``[target]`` and seed (the same for every reader)."""
    t = scenario.target
    motion = getattr(t, "motion", "still")
    if motion == "still":
        return still_path(t.x_m, t.y_m)
    if motion == "constant_velocity":
        vx, vy = constant_velocity(t)
        return constant_velocity_path(t.x_m, t.y_m, vx, vy, scenario.duration_s)
    if motion == "waypoints":
        return waypoint_path(t.waypoints)
    rng = np.random.default_rng(
        np.random.SeedSequence(shared_seed(scenario)).spawn(TARGET_STREAM + 1)[-1])
    return random_walk_path(t.x_m, t.y_m, math.radians(t.heading_deg), t.speed_mps,
                            t.turn_rate_max_radps, t.turn_interval_s, scenario.duration_s, rng)


def constant_velocity(target) -> tuple[float, float]:
    """v [m/s] of a constant-velocity ``[target]``: ``velocity_mps``, or speed and heading."""
    if target.velocity_mps is not None:
        return float(target.velocity_mps[0]), float(target.velocity_mps[1])
    psi = math.radians(target.heading_deg)
    return target.speed_mps * math.cos(psi), target.speed_mps * math.sin(psi)


def path_stats(path: TargetPath) -> tuple[float, float]:
    """(max speed [m/s], path length [m]) of H over the path's segments."""
    if path.times_s.size < 2:
        return 0.0, 0.0
    steps = np.hypot(*np.diff(path.xy_m, axis=0).T)
    return float(np.max(steps / np.diff(path.times_s))), float(steps.sum())


MOTION_KEYS = {
    "still": (),
    "constant_velocity": ("velocity_mps",),
    "waypoints": ("waypoints",),
    "random_walk": ("speed_mps", "heading_deg", "turn_rate_max_radps", "turn_interval_s"),
}
"""The ``[target]`` keys each motion takes (all required for it, refused for the others;
``constant_velocity`` takes ``velocity_mps`` or ``CONSTANT_VELOCITY_POLAR`` instead)."""

CONSTANT_VELOCITY_POLAR = ("speed_mps", "heading_deg")
"""The scalar form of a constant velocity: speed [m/s] and heading [deg]."""

MAX_TARGET_SPEED_MPS = 10.0
"""A target speed above this is a typo here (the robot drives at well under 1 m/s)."""


def _finite_number(value: object) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def check_motion(table: dict, duration_s: float, error: type[Exception]) -> dict:
    """Validate a ``[target]`` table (typed, defaults filled) and return the ``TargetConfig``
    fields; ``error(key, value, rule)`` for the first key that breaks its rule."""
    motion = table["motion"]
    if motion not in MOTIONS:
        raise error("target.motion", motion, f"must be one of {', '.join(MOTIONS)}")
    wanted = MOTION_KEYS[motion]
    if motion == "constant_velocity":
        wanted = _constant_velocity_keys(table, error)
    for kind, keys in MOTION_KEYS.items():
        for key in keys:
            if key in wanted and table[key] is None:
                raise error(f"target.{key}", None, f'is required with target.motion = "{motion}"')
            if key not in wanted and table[key] is not None:
                raise error(f"target.{key}", table[key],
                            f'applies only with target.motion = "{kind}" (this one is "{motion}")')
    out = dict(table)
    if motion == "constant_velocity" and table["velocity_mps"] is not None:
        out["velocity_mps"] = _velocity(table["velocity_mps"], error)
    elif motion == "constant_velocity":
        _speed_heading(table, error)
    elif motion == "waypoints":
        out["waypoints"] = _waypoints(table["waypoints"], table["x_m"], table["y_m"], error)
    elif motion == "random_walk":
        _random_walk(table, error)
    return out


def _constant_velocity_keys(table: dict, error) -> tuple[str, ...]:
    """The keys a constant-velocity target takes: ``velocity_mps``, or ``speed_mps`` and
    ``heading_deg`` (not both forms)."""
    polar = [k for k in CONSTANT_VELOCITY_POLAR if table[k] is not None]
    if table["velocity_mps"] is not None and polar:
        raise error(f"target.{polar[0]}", table[polar[0]],
                    "applies only without target.velocity_mps (give one form of the velocity)")
    return ("velocity_mps",) if table["velocity_mps"] is not None or not polar \
        else CONSTANT_VELOCITY_POLAR


def _speed_heading(table: dict, error) -> None:
    speed, heading = table["speed_mps"], table["heading_deg"]
    if not 0.0 <= speed <= MAX_TARGET_SPEED_MPS:
        raise error("target.speed_mps", speed, f"must be in [0, {MAX_TARGET_SPEED_MPS:g}] m/s")
    if not math.isfinite(heading):
        raise error("target.heading_deg", heading, "must be finite")


def _velocity(value: list, error) -> tuple[float, float]:
    if len(value) != 2 or not all(_finite_number(v) for v in value):
        raise error("target.velocity_mps", value, "must be [vx, vy], two finite numbers in m/s")
    if math.hypot(*value) > MAX_TARGET_SPEED_MPS:
        raise error("target.velocity_mps", value,
                    f"speed must be <= {MAX_TARGET_SPEED_MPS:g} m/s")
    return float(value[0]), float(value[1])


def _waypoints(value: list, x0: float, y0: float, error) -> tuple[tuple[float, float, float], ...]:
    rows = []
    for i, row in enumerate(value):
        if not (isinstance(row, list) and len(row) == 3 and all(_finite_number(v) for v in row)):
            raise error(f"target.waypoints[{i}]", row,
                        "must be [t_s, x_m, y_m], three finite numbers")
        rows.append(tuple(float(v) for v in row))
    if len(rows) < 2:
        raise error("target.waypoints", value, "needs at least two waypoints")
    if rows[0] != (0.0, float(x0), float(y0)):
        raise error("target.waypoints[0]", list(rows[0]),
                    f"must be [0, target.x_m, target.y_m] = [0, {x0:g}, {y0:g}]")
    for i in range(1, len(rows)):
        (t0, xa, ya), (t1, xb, yb) = rows[i - 1], rows[i]
        if not t1 > t0:
            raise error(f"target.waypoints[{i}]", list(rows[i]),
                        "times must increase strictly")
        if math.hypot(xb - xa, yb - ya) / (t1 - t0) > MAX_TARGET_SPEED_MPS:
            raise error(f"target.waypoints[{i}]", list(rows[i]),
                        f"implies a speed over {MAX_TARGET_SPEED_MPS:g} m/s")
    return tuple(rows)


def _random_walk(table: dict, error) -> None:
    speed, rate, interval = (table[k] for k in ("speed_mps", "turn_rate_max_radps",
                                                 "turn_interval_s"))
    if not 0.0 <= speed <= MAX_TARGET_SPEED_MPS:
        raise error("target.speed_mps", speed, f"must be in [0, {MAX_TARGET_SPEED_MPS:g}] m/s")
    if not 0.0 <= rate <= 20.0:
        raise error("target.turn_rate_max_radps", rate, "must be in [0, 20] rad/s")
    if not interval >= 0.01:
        raise error("target.turn_interval_s", interval, "must be >= 0.01 s")
    if not math.isfinite(table["heading_deg"]):
        raise error("target.heading_deg", table["heading_deg"], "must be finite")
