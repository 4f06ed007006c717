"""How well a least-squares fit pins its keys down: the Jacobian the judgement uses, residual
clusters, and the cluster-robust covariance.

The optimiser's own Jacobian is a finite difference over a step of 1 % of a key's scale. The
replay is MuJoCo with contacts, whose response to so small a step is partly numerical noise;
a key the predictions hardly depend on can then look sharply determined. The judgement uses
``judging_jacobian`` instead: each key moved by the very tolerance it is judged against
(``rel`` of its value), to both sides inside its bounds, and the *flatter* side kept. A key is
then only called pinned down when moving it that far either way makes the predictions
measurably worse.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from twin.fit.replay_sim import Predictions

CLUSTER_S = 0.5
"""Length of the blocks of a segment whose residuals are taken as one cluster [s]."""


def judging_step(value: float, scale: float, rel: float) -> float:
    """The step a key is judged over [key units]: ``rel`` of its value, or of a tenth of its
    scale for values near zero (the same tolerance the identifiability rule uses)."""
    return rel * max(abs(value), 0.1 * scale)


def judging_jacobian(fun: Callable[[np.ndarray], np.ndarray], z: np.ndarray,
                     at: np.ndarray, steps: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray) -> np.ndarray:
    """One-sided secant Jacobian of ``fun`` at ``z`` (residuals ``at``), column i over
    ``steps[i]`` (z units) to whichever side(s) stay inside [lower, upper]; of the two sides
    the one with the smaller change is kept (the conservative slope)."""
    columns = []
    for i, h in enumerate(steps):
        slopes = []
        for sign in (1.0, -1.0):
            moved = z.copy()
            moved[i] = z[i] + sign * h
            if lower[i] <= moved[i] <= upper[i]:
                slopes.append((fun(moved) - at) / (sign * h))
        if not slopes:  # the bounds are closer together than the step: nothing to judge on
            slopes.append(np.zeros_like(at))
        columns.append(min(slopes, key=lambda s: float(s @ s)))
    return np.column_stack(columns)


def _clusters(since: np.ndarray) -> np.ndarray:
    """Block ids: a new segment starts where the time since restart drops; each segment is
    cut into blocks of CLUSTER_S."""
    segment = np.cumsum(np.diff(since, prepend=np.inf) < 0) - 1
    return segment * 1000 + np.floor(since / CLUSTER_S).astype(np.int64)


def residual_clusters(preds: Sequence[Predictions]) -> np.ndarray:
    """The cluster of every entry of the concatenated ``residual_vector``s."""
    out = []
    for run, p in enumerate(preds):
        frames, readings = _clusters(p.frame_since_s), _clusters(p.reading_since_s)
        out.append(np.concatenate([frames, frames, frames, readings, readings]) + run * 10**9)
    return np.concatenate(out)


def uncertainty(jac: np.ndarray, residuals: np.ndarray, scale: np.ndarray,
                 clusters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standard errors [key units] and the correlation matrix, from J (z units) at the fit.

    Cluster-robust (sandwich) covariance with one cluster per CLUSTER_S block of a replay
    segment, because the errors within it are correlated: cov = A^-1 (sum_k g_k g_k^T) A^-1
    with A = J^T J, g_k = J_k^T r_k over block k's rows, times G / (G - 1) for G blocks. It is
    never taken below the plain s^2 A^-1 of independent residuals."""
    flat = ~np.any(jac != 0.0, axis=0)
    if flat.any():  # a key the residuals do not depend on at all: unknown, the rest judged alone
        sd, corr = np.full(jac.shape[1], math.inf), np.full((jac.shape[1],) * 2, math.nan)
        if not flat.all():
            keep = np.flatnonzero(~flat)
            sd[keep], corr[np.ix_(keep, keep)] = uncertainty(jac[:, keep], residuals,
                                                             scale[keep], clusters)
        return sd, corr
    m, p = jac.shape
    s2 = float(residuals @ residuals) / max(1, m - p)
    try:
        inverse = np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return np.full(p, math.inf), np.full((p, p), math.nan)
    cov = s2 * inverse
    if clusters.size == m:
        groups = np.unique(clusters)
        scores = np.array([jac[clusters == g].T @ residuals[clusters == g] for g in groups])
        if groups.size > p:
            meat = scores.T @ scores * groups.size / (groups.size - 1)
            robust = inverse @ meat @ inverse
            cov = np.where(np.diag(robust)[:, None] * np.diag(robust)[None, :]
                           > np.diag(cov)[:, None] * np.diag(cov)[None, :], robust, cov)
        else:
            cov = np.full((p, p), math.inf)
    diag = np.diag(cov)
    if np.any(diag <= 0) or not np.all(np.isfinite(diag)):
        return np.full(p, math.inf), np.full((p, p), math.nan)
    sd = np.sqrt(diag)
    return sd * scale, cov / np.outer(sd, sd)


BOOTSTRAP_RESAMPLES = 400


def residual_segments(preds: Sequence[Predictions]) -> np.ndarray:
    """The replay segment (run, restart) of every entry of the concatenated
    ``residual_vector``s: the units a block bootstrap resamples."""
    return residual_clusters(preds) // 1000


def segment_bootstrap(jac: np.ndarray, residuals: np.ndarray, scale: np.ndarray,
                      segments: np.ndarray, resamples: int = BOOTSTRAP_RESAMPLES,
                      seed: int = 0) -> np.ndarray:
    """Standard errors [key units] from a block bootstrap over replay segments, linearised at
    the fit: each resample draws the segments with replacement (G of G), and the estimate
    moves by the Gauss-Newton step dz = (sum_s w_s J_s^T J_s)^-1 sum_s w_s J_s^T r_s of the
    resampled data (w_s: how often segment s was drawn); the standard error is the spread
    (sd) of those steps. The residuals' own spread between segments sets it, whatever their
    correlation within one. Infinite with fewer than 2 segments more than keys, or a
    singular resample."""
    groups = np.unique(segments)
    p = jac.shape[1]
    if groups.size < p + 2:
        return np.full(p, math.inf)
    hessians = np.array([jac[segments == g].T @ jac[segments == g] for g in groups])
    scores = np.array([jac[segments == g].T @ residuals[segments == g] for g in groups])
    rng = np.random.default_rng(seed)
    steps = []
    for _ in range(resamples):
        weight = np.bincount(rng.integers(0, groups.size, groups.size), minlength=groups.size)
        try:
            steps.append(np.linalg.solve(np.tensordot(weight, hessians, 1),
                                         weight @ scores))
        except np.linalg.LinAlgError:
            return np.full(p, math.inf)
    return np.std(np.asarray(steps), axis=0, ddof=1) * scale
