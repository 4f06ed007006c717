"""Fit scenario keys to lab runs by least squares on the H-second prediction errors.

Residuals (``replay_sim.predict`` at horizon H, every run) are the prediction errors scaled by
nominal measurement scales: position (x, y) / ``SIGMA_POSITION_M``, heading /
``SIGMA_HEADING_RAD``, encoder rim speeds (left, right) / ``SIGMA_WHEEL_MPS``. The parameters
are solved for in units of a typical magnitude (z = x / scale) with scipy's trust-region
reflective ``least_squares`` inside each key's range, the Jacobian by finite differences.

Standard errors: the residuals are correlated within a replay segment (its errors grow
together), so the covariance is the cluster-robust sandwich over 0.5 s blocks of the segments
(``uncertainty.uncertainty``), never below the plain s^2 (J^T J)^-1; with no more blocks than
keys it is infinite. J there is not the optimiser's 1 %-step Jacobian but each key moved by
its whole tolerance, the flatter side kept (``uncertainty.judging_jacobian``: MuJoCo's
response to a tiny step is partly noise). A key is reported *not identifiable* when its
standard error (for a time, combined with the replay's ``timing_resolution_s``) exceeds
``IDENTIFIABLE_REL`` of its value (or of a tenth of its scale, for values near zero): the data
do not pin it down, and it is left out of FIT.toml instead of being written as noise.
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
from twin.fit.uncertainty import judging_jacobian, judging_step, residual_clusters, uncertainty
from twin.robot.robot_params import RANGES
from twin.scenario import Scenario, apply_overrides, validate

SIGMA_POSITION_M = 0.001
SIGMA_HEADING_RAD = 0.01
SIGMA_WHEEL_MPS = 0.001
IDENTIFIABLE_REL = 0.1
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
class FitResult:
    """Fitted keys: value, standard error, identifiable; residuals before and after."""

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

    @property
    def misfit(self) -> str | None:
        """Why the fitted values are not to be trusted as they stand, or None: the wheel-speed
        residual left after the fit is above WHEEL_MISFIT_MPS, so the model does not describe
        these runs and correlated keys may have traded one for another."""
        wheel = self.after["wheel_mps"]
        if not wheel > WHEEL_MISFIT_MPS:
            return None
        unfitted = [k for k in ("link.latency_s", "robot_model.motor_time_constant_s")
                    if k not in self.keys]
        hint = (f"fit {' and '.join(unfitted)} too" if unfitted else
                "suspect command timing that jitters (a stalled robot server, a loaded PC): "
                "correlated keys such as the latency and the motor time constant may have "
                "traded one for the other")
        return (f"the wheel-speed residual after the fit is {1000 * wheel:.2f} mm/s, above "
                f"{1000 * WHEEL_MISFIT_MPS:g} mm/s: the actuator model does not fit these "
                f"runs; {hint}")

    def fitted(self) -> dict[str, float]:
        """The identifiable keys and their values (what FIT.toml holds)."""
        return {k: v for k, v, ok in zip(self.keys, self.values, self.identifiable, strict=True)
                if ok}

    def report(self) -> dict[str, Any]:
        return {
            "horizon_s": self.horizon_s, "samples": self.samples,
            "timing_resolution_s": self.timing_resolution_s,
            "evaluations": self.evaluations,
            "params": {k: {"initial": x0, "value": x, "std_error": se, "identifiable": ok}
                       for k, x0, x, se, ok in zip(self.keys, self.initial, self.values,
                                                    self.std_errors, self.identifiable,
                                                    strict=True)},
            "correlation": [list(row) for row in self.correlation],
            "residual_rms_before": self.before, "residual_rms_after": self.after,
            "misfit": self.misfit,
            "cost_before": self.cost_before, "cost_after": self.cost_after,
        }


def _scenario(raw: Mapping[str, Any], keys: Sequence[str], values: Sequence[float]) -> Scenario:
    return validate(apply_overrides(raw, dict(zip(keys, values, strict=True))))


def calibrate(runs: Sequence[LabRun], raws: Sequence[Mapping[str, Any]], keys: Sequence[str],
              horizon_s: float = 1.0, max_evaluations: int = 200) -> FitResult:
    """Fit ``keys`` to ``runs`` (each replayed on its raw scenario ``raws[i]``, whose values
    of the keys are the starting point)."""
    keys = tuple(keys)
    base = [validate(raw) for raw in raws]
    x0 = np.array([_value(base[0], key) for key in keys])
    scale = np.array([max(abs(v), FITTABLE[k][2]) for k, v in zip(keys, x0, strict=True)])
    lower = np.array([FITTABLE[k][0] for k in keys]) / scale
    upper = np.array([FITTABLE[k][1] for k in keys]) / scale
    z0 = np.clip(x0 / scale, lower, upper)
    plans = [make_plan(run, scenario, horizon_s) for run, scenario in zip(runs, base,
                                                                             strict=True)]

    def predictions(z: np.ndarray) -> list[Predictions]:
        values = [float(v) for v in z * scale]
        return [predict(run, _scenario(raw, keys, values), horizon_s, plan)
                for run, raw, plan in zip(runs, raws, plans, strict=True)]

    def fun(z: np.ndarray, pose: bool = True) -> np.ndarray:
        return np.concatenate([residual_vector(p, pose) for p in predictions(z)])

    first = fun(z0)
    if first.size <= len(keys):
        raise ScenarioError("LAB_RUN", [str(r.path) for r in runs],
                            f"{first.size} residuals for {len(keys)} keys: runs too short for "
                            f"H = {horizon_s:g} s")
    options = {"method": "trf", "x_scale": 1.0, "diff_step": DIFF_STEP, "xtol": 1e-6,
               "ftol": 1e-8}
    start, evaluations = z0, 0
    wheel = [i for i, k in enumerate(keys) if k in WHEEL_KEYS]
    if wheel and len(wheel) < len(keys):
        # Stage 1: the wheel keys on the encoder readings alone, so the pose data (which see
        # only the sum of the delays) cannot trade one delay for another.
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
    values = solution.x * scale
    steps = np.array([judging_step(v, sc, IDENTIFIABLE_REL)
                      for v, sc in zip(values, scale, strict=True)]) / scale
    jac = judging_jacobian(fun, solution.x, solution.fun, steps, lower, upper)
    se, corr = uncertainty(jac, solution.fun, scale, residual_clusters(predictions(solution.x)))
    resolution = timing_resolution_s(runs, base)
    floor = [resolution if k in TIME_KEYS else 0.0 for k in keys]
    identifiable = tuple(
        bool(math.isfinite(s) and math.hypot(s, f) <= judging_step(v, sc, IDENTIFIABLE_REL))
        for s, f, v, sc in zip(se, floor, values, scale, strict=True))
    return FitResult(
        keys=keys, initial=tuple(float(v) for v in x0), values=tuple(float(v) for v in values),
        std_errors=tuple(float(s) for s in se), identifiable=identifiable,
        correlation=tuple(tuple(float(c) for c in row) for row in corr),
        before=error_rms(predictions(z0)), after=error_rms(predictions(solution.x)),
        cost_before=float(0.5 * first @ first), cost_after=float(solution.cost),
        evaluations=evaluations + int(solution.nfev), samples=int(first.size),
        horizon_s=float(horizon_s), timing_resolution_s=resolution,
    )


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


def _value(scenario: Scenario, key: str) -> float:
    section, name = key.split(".")
    return float(getattr(getattr(scenario, section), name))
