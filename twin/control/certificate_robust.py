"""The certificate of ``blf_robust``: what its guard proves, what it assumes, and what is measured.

Proven (``control.blf_robust``, docs/robust-law.md), for the kinematic unicycle at speed V whose
turn starts within a reaction time tau_a of the trigger tick: if at every trigger the estimate is
within (eps_r, eps_v) of the truth and the bearing is in (0, pi), then

    r_1     = r_a - V tau_a,   tau_a = T_loop + link latency + Omega_g d_w / (2 a_wheel)
    R_turn  = sqrt(r_1^2 + rho^2) - rho,   rho = V / Omega_g             (the turn-away circle)
    band    = sqrt(1 - (eps_v / V)^2)                                   (near-tangent, guard silent)
    min r  >= guaranteed = min(r_s + m_g, R_turn) band                  (must be >= r_s)

and a turn ends receding or on a chord passing at >= r_s + m_g as long as
acos(-eps_v / V) + (pi / 2)(1 + rho / R_turn) < 3 pi / 2 (``turn_ends_clear``). The wheels need
V + Omega_g d_w / 2 <= the hardware limit. Outside C_a the law is the paper's, certified as the
paper's (``Certificate`` of law "blf": Assumption 1, Theta, Delta, wheels).

Assumed, not proven: that the estimator's error stays within (eps_r, eps_v). Gaussian noise
exceeds any bound with some probability, and a filter's lag error grows with the range
acceleration, so the certificate only predicts it from the scenario's ``[ranging]`` /
``[estimator]`` (``predict_errors``):

    error_r = 3 s_r + V tau_r + a_ref b_r + bias,   error_v = 3 s_v + a_ref tau_v,
    a_ref = V^2 (1/r_d + 1/r_a)

s_r, s_v [m, m/s] the steady-state noise std of (r_hat, rdot_hat); tau_r [s] the range's delay
(latency, and the hold of an Euler kind's reading); b_r [s^2] and tau_v [s] the filter's
steady-state bias of r_hat and rdot_hat per unit range acceleration (a ramp in rdot), latency
included in tau_v; a_ref [m/s^2] the range acceleration of a robot circling at r_d whose line of
sight turns at up to V / r_a; bias the radio's systematic error bound. ``certified`` needs the
prediction within (eps_r, eps_v); whether the law keeps r_s when it is not is measured (the sweep
scenarios/sweeps/robust_ranging.toml), never claimed here. Noise-free, the lag the law tolerates
is tau_r <= eps_r / V and tau_v <= eps_v / a_ref.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from twin.control.blf_robust import RobustBLFParams
from twin.control.certificate import certify
from twin.control.certificate_record import Certificate

SIGMAS = 3.0
"""The error prediction's noise multiple: 3 standard deviations."""


@dataclass(frozen=True)
class SensorModel:
    """What the scenario says about the range the law gets, in SI.

    kind: ``estimator.kind``; noise_std_m: sigma of one reading [m]; rate_hz: readings per second
    the estimator sees [Hz]; latency_s: from a reading's instant to the controller [s];
    accel_std_mps2: the filters' sigma_a [m/s^2] (NaN for the Euler kinds); filter_noise_std_m:
    the sigma the filters are tuned for [m] (NaN: noise_std_m); window_s: the line fit's window
    [s] (NaN otherwise); bias_m: a bound on the reading's systematic error [m]; unmodelled: what
    the error model leaves out (outliers, losses), "" when nothing; source: "mocap" or "radio".
    """

    kind: str
    noise_std_m: float
    rate_hz: float
    latency_s: float
    accel_std_mps2: float = math.nan
    filter_noise_std_m: float = math.nan
    window_s: float = math.nan
    bias_m: float = 0.0
    unmodelled: str = ""
    source: str = "mocap"


@dataclass(frozen=True)
class ErrorPrediction:
    """Steady-state noise std s_r [m], s_v [m/s] of (r_hat, rdot_hat); the range's delay tau_r
    [s]; the biases per unit range acceleration b_r [s^2] (range) and tau_v [s] (range rate);
    and how they were derived (one sentence)."""

    range_std_m: float
    rdot_std_mps: float
    range_lag_s: float
    range_accel_bias_s2: float
    rdot_lag_s: float
    derivation: str


def kalata_gains(tracking_index: float) -> tuple[float, float]:
    """(alpha, beta) of the steady-state constant-velocity filter for lambda > 0
    (docs/estimators.md; the formula of ``twin.controller.alpha_beta``, a layer above)."""
    lam = tracking_index
    root = math.sqrt(lam * lam + 8.0 * lam)
    alpha = -(lam * lam + 8.0 * lam - (lam + 4.0) * root) / 8.0
    beta = (lam * lam + 4.0 * lam - lam * root) / 4.0
    return alpha, beta


def predict_errors(sensor: SensorModel) -> ErrorPrediction:
    """The estimator's steady-state error model (module docstring), per kind:

    euler_*: s_r = sigma, s_v = sqrt(2) sigma f, tau_r = latency + 1/f, b_r = 0,
        tau_v = latency + 1/(2f)
    kalman, alpha_beta (T = 1/f, lambda = sigma_a T^2 / sigma, (alpha, beta) = Kalata's gains):
        s_r^2 = sigma^2 (2 alpha^2 + beta (2 - 3 alpha)) / (alpha (4 - 2 alpha - beta))
        s_v^2 = (sigma / T)^2 2 beta^2 / (alpha (4 - 2 alpha - beta))
        tau_r = latency, b_r = T^2 (1 - alpha) / beta, tau_v = latency + T (alpha - beta/2) / beta
    line_fit (N = f W readings): s_v^2 = 12 sigma^2 / (f W^3), s_r^2 = sigma^2 (4N + 2)/(N (N - 1)),
        tau_r = latency, b_r = W^2 / 12, tau_v = latency + W / 2.
    """
    sigma, f, lat = sensor.noise_std_m, sensor.rate_hz, sensor.latency_s
    T = 1.0 / f
    if sensor.kind in ("euler_loop", "euler_stamp"):
        return ErrorPrediction(sigma, math.sqrt(2.0) * sigma * f, lat + T, 0.0, lat + T / 2,
                               f"Euler difference of readings {T:.4g} s apart: s_v = sqrt(2) "
                               f"sigma f, lag half a period plus the latency {lat:g} s")
    if sensor.kind in ("kalman", "alpha_beta"):
        tuned = sensor.filter_noise_std_m if math.isfinite(sensor.filter_noise_std_m) else sigma
        lam = sensor.accel_std_mps2 * T * T / tuned
        a, b = kalata_gains(lam)
        den = a * (4.0 - 2.0 * a - b)
        s_r = sigma * math.sqrt((2 * a * a + b * (2 - 3 * a)) / den)
        s_v = sigma / T * math.sqrt(2 * b * b / den)
        tau_v = lat + T * (a - b / 2) / b
        return ErrorPrediction(s_r, s_v, lat, T * T * (1 - a) / b, tau_v,
                               f"steady-state gains alpha = {a:.4g}, beta = {b:.4g} (lambda = "
                               f"{lam:.3g} from sigma_a = {sensor.accel_std_mps2:g} m/s^2, "
                               f"{f:g} readings/s), plus the latency {lat:g} s")
    if sensor.kind == "line_fit":
        W = sensor.window_s
        n = max(f * W, 3.0)
        return ErrorPrediction(sigma * math.sqrt((4 * n + 2) / (n * (n - 1))),
                               math.sqrt(12.0 * sigma * sigma / (f * W ** 3)), lat, W * W / 12,
                               lat + W / 2,
                               f"least-squares line over W = {W:.4g} s ({n:.0f} readings): the "
                               f"slope lags by W / 2, plus the latency {lat:g} s")
    raise ValueError(f"estimator kind {sensor.kind!r} has no error model")


@dataclass(frozen=True)
class RobustCertificate:
    """Result of ``certify_robust`` (module docstring); units in the field names or SI."""

    paper: Certificate
    range_error_m: float
    rdot_error_mps: float
    guard_turn_rate_radps: float
    guard_level_m: float
    reaction_s: float
    turn_start_range_m: float
    turn_radius_m: float
    turn_min_range_m: float
    band_factor: float
    guaranteed_min_range_m: float
    guard_bound_holds: bool
    turn_ends_clear: bool
    guard_wheel_speed_mps: float
    guard_wheels_fit: bool
    reference_accel_mps2: float
    tolerated_range_lag_s: float
    tolerated_rdot_lag_s: float
    tolerated_rdot_error_mps: float
    sensor: SensorModel
    prediction: ErrorPrediction
    predicted_range_error_m: float
    predicted_rdot_error_mps: float
    errors_within_bounds: bool
    certified: bool
    reasons: tuple[str, ...]
    proven: tuple[str, ...]
    assumed: tuple[str, ...]
    measured: tuple[str, ...]
    law: str = "blf_robust"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the paper's part under "paper", non-finite numbers as None."""
        out: dict[str, Any] = {}
        for key, value in asdict(self).items():
            if key == "paper":
                out[key] = self.paper.to_dict()
            elif isinstance(value, dict):
                out[key] = {k: _plain(v) for k, v in value.items()}
            elif isinstance(value, tuple):
                out[key] = list(value)
            else:
                out[key] = _plain(value)
        return out


def _plain(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass(frozen=True)
class Plant:
    """What the reaction time needs: controller period [s], command link latency [s], wheel
    base d_w [m], per-wheel speed limit [m/s], wheel acceleration a_wheel [m/s^2]."""

    loop_period_s: float
    link_latency_s: float
    wheel_base_m: float
    wheel_limit_mps: float
    wheel_accel_mps2: float


def certify_robust(params: RobustBLFParams, r0_m: float, theta0_rad: float, plant: Plant,
                   sensor: SensorModel) -> RobustCertificate:
    """The certificate of the guarded law ``params`` for a start (r0 [m], theta0 [rad]) on
    ``plant`` with range from ``sensor`` (module docstring)."""
    blf, V = params.blf, params.blf.speed_mps
    c = blf.circles
    paper = certify(c, V, blf.delta, blf.kappa, r0_m, theta0_rad, direction=blf.direction,
                    law="blf", wheel_base_m=plant.wheel_base_m,
                    wheel_limit_mps=plant.wheel_limit_mps, barrier_floor=blf.barrier_floor)
    eps_r, eps_v = params.range_error_m, params.rdot_error_mps
    omega_g = params.guard_turn_rate_radps
    level, rho = params.guard_level_m, V / omega_g
    tau_a = (plant.loop_period_s + plant.link_latency_s
             + omega_g * plant.wheel_base_m / (2.0 * plant.wheel_accel_mps2))
    r_1 = max(c.auxiliary_m - V * tau_a, 0.0)
    r_turn = math.sqrt(r_1 * r_1 + rho * rho) - rho
    band = math.sqrt(1.0 - (eps_v / V) ** 2)
    guaranteed = min(level, r_turn) * band
    clear = math.acos(-eps_v / V) + 0.5 * math.pi * (1.0 + rho / r_turn) < 1.5 * math.pi \
        if r_turn > 0 else False
    wheel = V + 0.5 * omega_g * plant.wheel_base_m
    a_ref = V * V * (1.0 / c.desired_m + 1.0 / c.auxiliary_m)
    pred = predict_errors(sensor)
    err_r = (SIGMAS * pred.range_std_m + V * pred.range_lag_s + a_ref * pred.range_accel_bias_s2
             + sensor.bias_m)
    err_v = SIGMAS * pred.rdot_std_mps + a_ref * pred.rdot_lag_s
    base = min(level, r_turn)
    tol_v = V * math.sqrt(max(0.0, 1.0 - (c.safety_m / base) ** 2)) if base > 0 else 0.0
    values = dict(
        guard_bound_holds=bool(guaranteed >= c.safety_m), turn_ends_clear=bool(clear),
        guard_wheels_fit=bool(wheel <= plant.wheel_limit_mps),
        errors_within_bounds=bool(err_r <= eps_r and err_v <= eps_v and not sensor.unmodelled),
    )
    reasons = _reasons(paper, {**values, "unmodelled": sensor.unmodelled}, guaranteed=guaranteed,
                       r_s=c.safety_m, wheel=wheel, limit=plant.wheel_limit_mps, err_r=err_r,
                       err_v=err_v, eps_r=eps_r, eps_v=eps_v, pred=pred)
    return RobustCertificate(
        paper=paper, range_error_m=eps_r, rdot_error_mps=eps_v, guard_turn_rate_radps=omega_g,
        guard_level_m=level, reaction_s=tau_a, turn_start_range_m=r_1, turn_radius_m=rho,
        turn_min_range_m=r_turn, band_factor=band, guaranteed_min_range_m=guaranteed,
        guard_wheel_speed_mps=wheel, reference_accel_mps2=a_ref,
        tolerated_range_lag_s=eps_r / V, tolerated_rdot_lag_s=eps_v / a_ref,
        tolerated_rdot_error_mps=tol_v, sensor=sensor, prediction=pred,
        predicted_range_error_m=err_r, predicted_rdot_error_mps=err_v,
        certified=not reasons, reasons=tuple(reasons), proven=_proven(guaranteed, c.safety_m),
        assumed=_assumed(eps_r, eps_v), measured=MEASURED, **values,
    )


MEASURED = (
    "how often the estimator's error leaves (eps_r, eps_v), and whether r_s holds then: the "
    "sweep scenarios/sweeps/robust_ranging.toml (docs/robust-law.md)",
    "the convergence onto r_d (the guard's price): scenarios/sweeps/robust_mocap.toml",
)


def _proven(guaranteed: float, r_s: float) -> tuple[str, ...]:
    return (
        f"kinematic unicycle, errors within the bounds at each trigger: min range >= "
        f"{guaranteed:.4f} m (r_s = {r_s:g} m)",
        "outside C_a the paper's law and its certificate (Theorems 1-2, 5)",
    )


def _assumed(eps_r: float, eps_v: float) -> tuple[str, ...]:
    return (
        f"|r_hat - r| <= eps_r = {eps_r:g} m and |rdot_hat - rdot| <= eps_v = {eps_v:g} m/s at "
        "each tick the guard triggers (noise and lag together); predicted below, not proven",
        "the true bearing is in (0, pi) when the guard triggers",
    )


def _reasons(paper: Certificate, ok: dict[str, Any], *, guaranteed, r_s, wheel, limit, err_r,
             err_v, eps_r, eps_v, pred: ErrorPrediction) -> list[str]:
    """One sentence per failed condition: the paper's reasons, then the guard's."""
    out = list(paper.reasons)
    if pred_unmodelled := ok.get("unmodelled"):
        out.append(f"the error model leaves out {pred_unmodelled}: the proof's premise cannot be "
                   "predicted; safety is then measured only")
    if not ok["guard_bound_holds"]:
        out.append(f"guard bound min(L, R_turn) sqrt(1 - (eps_v/V)^2) = {guaranteed:.4g} m < "
                   f"r_s = {r_s:g} m")
    if not ok["turn_ends_clear"]:
        out.append("a guard turn may end approaching from the far side: acos(-eps_v/V) + "
                   "(pi/2)(1 + rho/R_turn) >= 3 pi/2")
    if not ok["guard_wheels_fit"]:
        out.append(f"guard turn needs {wheel:.4g} m/s per wheel > limit {limit:.4g} m/s")
    if err_r > eps_r:
        out.append(f"predicted range error {err_r:.4g} m (3 x {pred.range_std_m:.3g} m noise, "
                   f"delay {pred.range_lag_s:.3g} s, lag bias {pred.range_accel_bias_s2:.3g} s^2 "
                   f"x a_ref) > eps_r = {eps_r:g} m: the proof's premise "
                   "is not predicted to hold; safety is then measured only")
    if err_v > eps_v:
        out.append(f"predicted range-rate error {err_v:.4g} m/s (3 x {pred.rdot_std_mps:.3g} m/s "
                   f"noise, lag {pred.rdot_lag_s:.3g} s x a_ref) > eps_v = {eps_v:g} m/s: the "
                   "proof's premise is not predicted to hold; safety is then measured only")
    return out
