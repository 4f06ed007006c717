"""Fit scenario keys to lab runs by least squares on the H-second prediction errors.

Residuals (``replay_sim.predict`` at horizon H, every run) are the prediction errors scaled by
nominal measurement scales: position (x, y) / ``SIGMA_POSITION_M``, heading /
``SIGMA_HEADING_RAD``, encoder rim speeds (left, right) / ``SIGMA_WHEEL_MPS``. The parameters
are solved for in units of a typical magnitude (z = x / scale) with scipy's trust-region
reflective ``least_squares`` inside each key's range, the Jacobian by finite differences.

A global search comes first (``twin.fit.search``): each latency's cost profile over a whole
grid with a screening model, the local fit started from the best cell and from every second
minimum within the noise, the best kept (``calibrate``); the profiles go into the report.

Standard errors, from the data's own spread: the larger of the cluster-robust sandwich over
0.5 s blocks of the replay segments (``uncertainty.uncertainty``, never below the plain
s^2 (J^T J)^-1) and a block bootstrap over whole segments (``uncertainty.segment_bootstrap``),
combined in quadrature with two systematic terms: for a time key the replay's
``timing_resolution_s``, and for every key how far the fit moves when the ``E`` readings are
``dspic.AGE_SD_S`` older than assumed (``age_sensitivity``: the dsPic's latch phase is unknown).
J there is not the optimiser's 1 %-step Jacobian but each key moved by its whole tolerance,
the flatter side kept (``uncertainty.judging_jacobian``: MuJoCo's response to a tiny step is
partly noise). A key is reported *not identifiable* when its standard error exceeds
``tolerance(key)`` of its value (10 %; the motor time constant 20 %; of a tenth of its scale
for values near zero): the data do not pin it down, and it is left out of FIT.toml instead of
being written as noise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from twin.errors import ScenarioError
from twin.fit.lab_run import LabRun
from twin.fit.replay_sim import Predictions, heading_error, make_plan, predict
from twin.fit.search import SEPARATION_S, Profile, mocap_profile, tau_for, wheel_profile
from twin.fit.timing import Timing, measure_timing
from twin.fit.uncertainty import (
    judging_jacobian,
    judging_step,
    residual_clusters,
    residual_segments,
    segment_bootstrap,
    uncertainty,
)
from twin.robot.dspic import AGE_SD_S, MEAN_AGE_S
from twin.robot.robot_params import RANGES
from twin.scenario import Scenario, apply_overrides, validate

SIGMA_POSITION_M = 0.001
SIGMA_HEADING_RAD = 0.01
SIGMA_WHEEL_MPS = 0.001
IDENTIFIABLE_REL = 0.1
MOTOR_IDENTIFIABLE_REL = 0.2
"""The motor time constant's tolerance: a first-order stand-in for the dsPic's PID, it is
judged to 20 % (issue 22's tolerance for it), every other key to IDENTIFIABLE_REL."""


def tolerance(key: str) -> float:
    """The relative tolerance a key's standard error is judged against."""
    return MOTOR_IDENTIFIABLE_REL if key == "robot_model.motor_time_constant_s" else (
        IDENTIFIABLE_REL)

WHEEL_MISFIT_MPS = SIGMA_WHEEL_MPS
"""A wheel-speed residual RMS after the fit above the nominal measurement scale says the
actuator model does not fit the runs. Measured against the stand-in robot: a good fit leaves
0.20-0.24 mm/s (about the encoder's quantisation), the uncalibrated twin 2.0 mm/s, a fit to a
run taken while the machine was overloaded 2.5 mm/s."""
DIFF_STEP = 1e-2
"""Finite-difference step in units of each key's scale (so 0.1 ms for a 10 ms latency)."""

LATENCY_BOUNDS = (0.0, 0.5)
FITTABLE: dict[str, tuple[float, float, float]] = {
    "link.latency_s": (*LATENCY_BOUNDS, 0.01),
    "mocap.latency_s": (*LATENCY_BOUNDS, 0.01),
    "robot_model.wheel_radius_m": (*RANGES["wheel_radius_m"], 0.021),
    "robot_model.axle_track_m": (*RANGES["axle_track_m"], 0.1054),
    "robot_model.motor_time_constant_s": (*RANGES["motor_time_constant_s"], 0.01),
    "robot_model.wheel_armature_kgm2": (*RANGES["wheel_armature_kgm2"], 1e-4),
    "robot_model.wheel_accel_limit_radps2": (*RANGES["wheel_accel_limit_radps2"], 130.0),
    "robot_model.tyre_friction": (*RANGES["tyre_friction"], 1.0),
    "robot_model.mass_kg": (*RANGES["mass_kg"], 0.54),
}
"""Key -> (lower bound, upper bound, scale) of every key ``twin calibrate`` can fit."""


def parse_params(text: str) -> tuple[str, ...]:
    """``"link.latency_s,robot_model.wheel_radius_m"`` -> the keys; ScenarioError otherwise."""
    keys = tuple(k.strip() for k in text.split(",") if k.strip())
    if not keys:
        raise ScenarioError("--params", text, "give at least one key")
    for key in keys:
        if key not in FITTABLE:
            raise ScenarioError("--params", key, f"not fittable; choose from {', '.join(FITTABLE)}")
    if len(set(keys)) != len(keys):
        raise ScenarioError("--params", text, "lists a key twice")
    return keys


WHEEL_KEYS = ("link.latency_s", "robot_model.motor_time_constant_s",
              "robot_model.wheel_armature_kgm2", "robot_model.wheel_accel_limit_radps2")
"""Keys the encoder readings alone determine (command -> wheel rate): fitted first on them."""


def residual_vector(pred: Predictions, pose: bool = True) -> np.ndarray:
    """The scaled prediction errors of one replay (see the module docstring); ``pose=False``
    keeps the wheel-speed part only."""
    wheel = [(pred.left_pred - pred.left_meas) / SIGMA_WHEEL_MPS,
             (pred.right_pred - pred.right_meas) / SIGMA_WHEEL_MPS]
    if not pose:
        return np.concatenate(wheel)
    return np.concatenate([
        (pred.x_pred - pred.x_meas) / SIGMA_POSITION_M,
        (pred.y_pred - pred.y_meas) / SIGMA_POSITION_M,
        heading_error(pred) / SIGMA_HEADING_RAD,
        *wheel,
    ])


def error_rms(preds: Sequence[Predictions]) -> dict[str, float]:
    """RMS position [m], heading [rad] and wheel-speed [m/s] errors over every sample."""
    pos = np.concatenate([np.hypot(p.x_pred - p.x_meas, p.y_pred - p.y_meas) for p in preds])
    head = np.concatenate([heading_error(p) for p in preds])
    wheel = np.concatenate([np.r_[p.left_pred - p.left_meas, p.right_pred - p.right_meas]
                            for p in preds])
    rms = lambda a: float(np.sqrt(np.mean(a * a))) if a.size else math.nan  # noqa: E731
    return {"position_m": rms(pos), "heading_rad": rms(head), "wheel_mps": rms(wheel)}


@dataclass(frozen=True)
class Rival:
    """A local fit started from a second minimum of a latency's profile: where it started,
    where it ended [key units] and its cost."""

    start: tuple[float, ...]
    values: tuple[float, ...]
    cost: float


@dataclass(frozen=True)
class FitResult:
    """Fitted keys: value, standard error, identifiable; residuals before and after; the
    global search's profiles and the fits from their second minima."""

    keys: tuple[str, ...]
    initial: tuple[float, ...]
    values: tuple[float, ...]
    std_errors: tuple[float, ...]
    identifiable: tuple[bool, ...]
    correlation: tuple[tuple[float, ...], ...]
    before: dict[str, float]
    after: dict[str, float]
    cost_before: float
    cost_after: float
    evaluations: int
    samples: int
    horizon_s: float
    timing_resolution_s: float = 0.0
    search_start: tuple[float, ...] = ()
    profiles: tuple[Profile, ...] = ()
    rivals: tuple[Rival, ...] = ()
    sandwich_errors: tuple[float, ...] = ()
    bootstrap_errors: tuple[float, ...] = ()
    timing: Timing | None = None
    cost_noise: float = math.inf
    """A cost change the data cannot tell from noise: 9 cost_after / G (G blocks)."""

    @property
    def ambiguous(self) -> list[str]:
        """Second minima the data cannot tell from the fit: a fit from a second minimum of a
        latency profile that ended elsewhere (a latency more than ``SEPARATION_S`` away) at
        a cost within ``cost_noise`` of the best."""
        out = []
        for rival in self.rivals:
            apart = any(abs(v - x) > SEPARATION_S for k, v, x in
                        zip(self.keys, rival.values, self.values, strict=True)
                        if k in TIME_KEYS)
            if apart and rival.cost - self.cost_after < self.cost_noise:
                out.append(", ".join(f"{k} = {v:.4g}" for k, v in
                                     zip(self.keys, rival.values, strict=True)
                                     if k in TIME_KEYS))
        return out

    @property
    def misfit(self) -> str | None:
        """Why the fitted values are not to be trusted as they stand, or None, naming the
        likely cause from what was measured: a second minimum within the noise, the
        actuator keys left out, a key the data do not pin down, the commands' timing jitter
        (the run's own send intervals and round trips)."""
        causes = []
        if self.ambiguous:
            causes.append("the cost has a second minimum within the noise at "
                          + "; ".join(self.ambiguous) + ": the runs do not tell the two apart")
        wheel = self.after["wheel_mps"]
        if not wheel > WHEEL_MISFIT_MPS:
            return "; ".join(causes) or None
        unfitted = [k for k in ("link.latency_s", "robot_model.motor_time_constant_s")
                    if k not in self.keys]
        if unfitted:
            causes.append(f"fit {' and '.join(unfitted)} too")
        loose = [k for k, ok in zip(self.keys, self.identifiable, strict=True) if not ok]
        if loose:
            causes.append(f"not identifiable: {', '.join(loose)}")
        if self.timing is not None and self.timing.jittery:
            causes.append(self.timing.describe())
        if not causes:
            causes.append("neither a second minimum, nor a key left out, nor timing jitter "
                          "was measured: the twin's actuator model does not describe this "
                          "robot" + (f" ({self.timing.describe()})" if self.timing else ""))
        return (f"the wheel-speed residual after the fit is {1000 * wheel:.2f} mm/s, above "
                f"{1000 * WHEEL_MISFIT_MPS:g} mm/s: the actuator model does not fit these "
                f"runs; " + "; ".join(causes))

    def fitted(self) -> dict[str, float]:
        """The identifiable keys and their values (what FIT.toml holds)."""
        return {k: v for k, v, ok in zip(self.keys, self.values, self.identifiable, strict=True)
                if ok}

    def report(self) -> dict[str, Any]:
        extra = {"sandwich": self.sandwich_errors or (None,) * len(self.keys),
                 "bootstrap": self.bootstrap_errors or (None,) * len(self.keys),
                 "search_start": self.search_start or (None,) * len(self.keys)}
        return {
            "horizon_s": self.horizon_s, "samples": self.samples,
            "timing_resolution_s": self.timing_resolution_s,
            "evaluations": self.evaluations,
            "params": {k: {"initial": x0, "search_start": st, "value": x, "std_error": se,
                           "std_error_sandwich": sw, "std_error_bootstrap": bs,
                           "identifiable": ok}
                       for k, x0, st, x, se, sw, bs, ok in zip(
                           self.keys, self.initial, extra["search_start"], self.values,
                           self.std_errors, extra["sandwich"], extra["bootstrap"],
                           self.identifiable, strict=True)},
            "correlation": [list(row) for row in self.correlation],
            "residual_rms_before": self.before, "residual_rms_after": self.after,
            "misfit": self.misfit,
            "second_minima": self.ambiguous,
            "profiles": {p.key: p.report() for p in self.profiles},
            "rival_fits": [{"start": list(r.start), "values": list(r.values), "cost": r.cost}
                           for r in self.rivals],
            "timing": None if self.timing is None else self.timing.report(),
            "cost_before": self.cost_before, "cost_after": self.cost_after,
        }


def _scenario(raw: Mapping[str, Any], keys: Sequence[str], values: Sequence[float]) -> Scenario:
    return validate(apply_overrides(raw, dict(zip(keys, values, strict=True))))


LINK, MOCAP, MOTOR = "link.latency_s", "mocap.latency_s", "robot_model.motor_time_constant_s"


def search_starts(runs: Sequence[LabRun], keys: Sequence[str], x0: np.ndarray, dt: float
                  ) -> tuple[np.ndarray, list[np.ndarray], tuple[Profile, ...]]:
    """The global search (``twin.fit.search``): the start of the local fit (the best cell of
    each latency's profile, and the screening's motor time constant there), the starts from
    the profiles' second minima within the noise, and the profiles [key units]."""
    start, alternatives, profiles = x0.copy(), [], []
    index = {k: i for i, k in enumerate(keys)}
    if LINK in index:
        profile, tau = wheel_profile(runs, dt)
        profiles.append(profile)
        start[index[LINK]] = profile.best_s
        if MOTOR in index:
            start[index[MOTOR]] = tau
        for value, _ in profile.rivals:
            other = start.copy()
            other[index[LINK]] = value
            if MOTOR in index:
                other[index[MOTOR]] = tau_for(runs, dt, value)
            alternatives.append(other)
    if MOCAP in index:
        profile = mocap_profile(runs)
        profiles.append(profile)
        if math.isfinite(profile.best_s):
            start[index[MOCAP]] = profile.best_s
            for value, _ in profile.rivals:
                other = start.copy()
                other[index[MOCAP]] = value
                alternatives.append(other)
    return start, alternatives, tuple(profiles)


MAX_RIVALS = 3
"""At most this many second minima are fitted from (the nearest in cost first)."""


def calibrate(runs: Sequence[LabRun], raws: Sequence[Mapping[str, Any]], keys: Sequence[str],
              horizon_s: float = 1.0, max_evaluations: int = 200) -> FitResult:
    """Fit ``keys`` to ``runs`` (each replayed on its raw scenario ``raws[i]``, whose values
    of the keys are the ``initial`` point): the global search over the latencies, then the
    local fit from its best cell and from each second minimum, the best kept."""
    keys = tuple(keys)
    base = [validate(raw) for raw in raws]
    x0 = np.array([_value(base[0], key) for key in keys])
    scale = np.array([max(abs(v), FITTABLE[k][2]) for k, v in zip(keys, x0, strict=True)])
    lower = np.array([FITTABLE[k][0] for k in keys]) / scale
    upper = np.array([FITTABLE[k][1] for k in keys]) / scale
    dt = max(s.physics.timestep_s for s in base)
    searched, alternatives, profiles = search_starts(runs, keys, x0, dt)
    z0 = np.clip(x0 / scale, lower, upper)
    plans = [make_plan(run, scenario, horizon_s) for run, scenario in zip(runs, base,
                                                                             strict=True)]

    def predictions(z: np.ndarray, age: float = MEAN_AGE_S) -> list[Predictions]:
        values = [float(v) for v in z * scale]
        return [predict(run, _scenario(raw, keys, values), horizon_s, plan, age)
                for run, raw, plan in zip(runs, raws, plans, strict=True)]

    def fun(z: np.ndarray, pose: bool = True, age: float = MEAN_AGE_S) -> np.ndarray:
        return np.concatenate([residual_vector(p, pose) for p in predictions(z, age)])

    first = fun(z0)
    if first.size <= len(keys):
        raise ScenarioError("LAB_RUN", [str(r.path) for r in runs],
                            f"{first.size} residuals for {len(keys)} keys: runs too short for "
                            f"H = {horizon_s:g} s")
    fits = [_local_fit(fun, np.clip(x / scale, lower, upper), keys, lower, upper,
                       max_evaluations) for x in [searched, *alternatives[:MAX_RIVALS]]]
    best = min(range(len(fits)), key=lambda i: fits[i][0].cost)
    solution, evaluations = fits[best]
    evaluations = sum(e for _, e in fits)
    starts = [searched, *alternatives[:MAX_RIVALS]]
    rivals = tuple(Rival(tuple(float(v) for v in starts[i]),
                         tuple(float(v) for v in fits[i][0].x * scale), float(fits[i][0].cost))
                   for i in range(len(fits)) if i != best)
    values = solution.x * scale
    steps = np.array([judging_step(v, sc, tolerance(k))
                      for k, v, sc in zip(keys, values, scale, strict=True)]) / scale
    jac = judging_jacobian(fun, solution.x, solution.fun, steps, lower, upper)
    after_preds = predictions(solution.x)
    clusters = residual_clusters(after_preds)
    sandwich, corr = uncertainty(jac, solution.fun, scale, clusters)
    bootstrap = segment_bootstrap(jac, solution.fun, scale, residual_segments(after_preds))
    resolution = timing_resolution_s(runs, base)
    jitter = command_jitter_s(runs)
    floor = np.array([math.hypot(resolution, jitter) if k == MOTOR else
                      resolution if k in TIME_KEYS else 0.0 for k in keys])
    age = age_sensitivity(jac, fun(solution.x, age=MEAN_AGE_S + AGE_SD_S) - solution.fun)
    statistical = np.where(np.isfinite(bootstrap), np.maximum(sandwich, bootstrap), sandwich)
    se = np.sqrt(statistical ** 2 + floor ** 2 + (age * scale) ** 2)
    identifiable = tuple(
        bool(math.isfinite(e) and e <= judging_step(v, sc, tolerance(k)))
        for k, e, v, sc in zip(keys, se, values, scale, strict=True))
    return FitResult(
        keys=keys, initial=tuple(float(v) for v in x0), values=tuple(float(v) for v in values),
        std_errors=tuple(float(e) for e in se), identifiable=identifiable,
        correlation=tuple(tuple(float(c) for c in row) for row in corr),
        before=error_rms(predictions(z0)), after=error_rms(after_preds),
        cost_before=float(0.5 * first @ first), cost_after=float(solution.cost),
        evaluations=evaluations, samples=int(first.size),
        horizon_s=float(horizon_s), timing_resolution_s=resolution,
        search_start=tuple(float(v) for v in searched), profiles=profiles, rivals=rivals,
        sandwich_errors=tuple(float(v) for v in sandwich),
        bootstrap_errors=tuple(float(v) for v in bootstrap), timing=measure_timing(runs),
        cost_noise=9.0 * float(solution.cost) / max(1, np.unique(clusters).size),
    )


def age_sensitivity(jac: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """How far the fit moves [z units] when the ``E`` readings are AGE_SD_S older than
    assumed: the Gauss-Newton step -(J^T J)^-1 J^T dr of the residual change dr. The age of
    phase-locked readings is unknown by that much (``dspic.AGE_SD_S``), so this is a
    systematic standard error of every key (mostly the latencies, and what they pull with
    them), added in quadrature."""
    if not np.all(np.isfinite(jac)) or not np.any(jac):
        return np.zeros(jac.shape[1])
    step, *_ = np.linalg.lstsq(jac, -moved, rcond=None)
    return np.abs(step)


def _local_fit(fun: Any, start: np.ndarray, keys: tuple[str, ...], lower: np.ndarray,
               upper: np.ndarray, max_evaluations: int) -> tuple[Any, int]:
    """Trust-region least squares from ``start`` (z units): the wheel keys first on the
    encoder readings alone (the pose data see only the sum of the delays and could trade one
    for another), then every key on every residual. Returns the solution and the replays."""
    options = {"method": "trf", "x_scale": 1.0, "diff_step": DIFF_STEP, "xtol": 1e-6,
               "ftol": 1e-8}
    evaluations = 0
    wheel = [i for i, k in enumerate(keys) if k in WHEEL_KEYS]
    if wheel and len(wheel) < len(keys):
        def wheel_fun(zw: np.ndarray) -> np.ndarray:
            z = start.copy()
            z[wheel] = zw
            return fun(z, pose=False)

        stage = least_squares(wheel_fun, start[wheel], bounds=(lower[wheel], upper[wheel]),
                              max_nfev=max_evaluations, **options)
        start = start.copy()
        start[wheel] = stage.x
        evaluations += int(stage.nfev)
    solution = least_squares(fun, start, bounds=(lower, upper), max_nfev=max_evaluations,
                             **options)
    return solution, evaluations + int(solution.nfev)


def held_out_errors(runs: Sequence[LabRun], raws: Sequence[Mapping[str, Any]],
                    result: FitResult) -> dict[str, Any]:
    """Replay errors (``error_rms`` at the fit's horizon) of runs the fit did not see, with
    the starting values of the keys and with the fitted ones (only the identifiable keys, as
    FIT.toml holds them), and their ratio before / after."""
    fitted = result.fitted()
    out = []
    for run, raw in zip(runs, raws, strict=True):
        before = validate(raw)
        after = validate(apply_overrides(raw, fitted)) if fitted else before
        plan = make_plan(run, before, result.horizon_s)
        b = error_rms([predict(run, before, result.horizon_s, plan)])
        a = error_rms([predict(run, after, result.horizon_s, plan)])
        out.append({"run": str(run.path), "segments": len(plan.starts), "before": b,
                    "after": a, "fall": {k: (b[k] / a[k] if a[k] > 0 else math.inf)
                                         for k in b}})
    return {"horizon_s": result.horizon_s, "runs": out}


TIME_KEYS = ("link.latency_s", "mocap.latency_s", "robot_model.motor_time_constant_s")
"""Keys that are times: known at best to the replay's timing resolution."""


def timing_resolution_s(runs: Sequence[LabRun], scenarios: Sequence[Scenario]) -> float:
    """How well the replay knows when things happened [s]: an ``E`` reading somewhere in its
    round trip, a command applied on some physics step: hypot(dt, median RTT) / sqrt(12), the
    standard deviation of a uniform error over either. A time key whose statistical standard
    error is below this is still only known to this (a 2 ms motor constant is not resolved by
    data with a 2 ms step)."""
    dt = max(s.physics.timestep_s for s in scenarios)
    rtt = max(float(np.median(r.reading_rtt_s)) for r in runs)
    return math.hypot(dt, rtt) / math.sqrt(12.0)


def command_jitter_s(runs: Sequence[LabRun]) -> float:
    """How much the robot's own handling of a command jittered [s]: the robust sd of the ``E``
    round trips (0.7413 x their interquartile range), the worst run's. The replay knows each
    command's send time, not when a busy robot server applied it; a jitter of sd sigma
    blurs every step response by about sigma, which a fit reads as a slower motor, so the
    motor time constant is known at best to hypot(resolution, sigma)."""
    out = 0.0
    for run in runs:
        q1, q3 = np.percentile(run.reading_rtt_s, [25, 75])
        out = max(out, 0.7413 * float(q3 - q1))
    return out


def _value(scenario: Scenario, key: str) -> float:
    section, name = key.split(".")
    return float(getattr(getattr(scenario, section), name))
