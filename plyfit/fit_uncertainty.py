"""Uncertainty of a fit when the residuals are autocorrelated.

Residuals of one curve on its fit grid are strongly autocorrelated (correlated noise,
specimen-to-specimen variation, model error): 160 bins are not 160 independent
observations. plyfit's method, named ``"uncertainty_method"`` in fit.json:

``jacobian+iact``
    1. For each curve c, the integrated autocorrelation time of its residuals on the grid,
       tau_c = 1 + 2 sum_k rho_k, with rho_k the lag-k autocorrelation about zero (the model
       is the reference, so a curve offset by specimen scatter counts as correlated) and
       the sum truncated by Geyer's initial positive sequence rule; 1 <= tau_c <= n_c.
       ``n_eff,c = n_c / tau_c``.
    2. The inflation factor is the weight-averaged tau: tau = sum_c W_c tau_c / sum_c W_c
       (W_c the curve's share of the squared weights), ``n_eff = n / tau``.
    3. Covariance of x (log parameters) = tau s^2 (J^T J)^-1, s^2 = S / (n - p), S the
       weighted residual sum of squares and J the Jacobian at the optimum (central
       differences). Standard errors are reported in the parameter's units (delta method).
    4. Profile-likelihood 95 % intervals: for each free parameter the others are re-fitted on
       a path of fixed values; the interval is where the signed root
       z = sign(x - x_hat) sqrt((S_prof - S_min) / (tau s^2)) stays within +-q, with
       q the 97.5 % Student-t quantile at n_eff - p degrees of freedom -- the same scale as
       the standard errors, so a linear model gives the same interval both ways.

Flags: ``at_bound`` when the optimum lies within 1e-3 (in x) of a bound; ``identifiable``
False when a profile reaches a bound before z reaches +-q on either side (a flat profile),
or, without profiles, when the Wald interval leaves the bounds or the standard error of x
exceeds 1 (a factor e in the value).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats as _stats

from .fit_problem import FitProblem

UNCERTAINTY_METHOD = (
    "jacobian+iact: covariance = tau * s^2 * (J^T J)^-1 with tau the weight-averaged integrated "
    "autocorrelation time of each curve's residuals on its fit grid (1 + 2 sum of autocorrelations, "
    "Geyer initial-positive-sequence truncation), n_eff = n / tau; profile-likelihood 95 % intervals "
    "on the same scale (threshold q^2 * tau * s^2, q the Student-t 97.5 % quantile at n_eff - p dof)")

AT_BOUND_X = 1e-3


def integrated_autocorrelation_time(r: np.ndarray) -> float:
    """tau = 1 + 2 sum_{k>=1} rho_k (about zero), Geyer's initial positive sequence; in [1, n]."""
    r = np.asarray(r, float)
    n = r.size
    if n < 3:
        return 1.0
    denom = float(r @ r)
    if denom <= 0:
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acov = np.fft.irfft(f * np.conj(f))[:n] / denom  # rho_k, k = 0..n-1 (biased estimator)
    tau = -1.0
    prev = np.inf
    for m in range(n // 2):
        pair = acov[2 * m] + acov[2 * m + 1] if 2 * m + 1 < n else acov[2 * m]
        if pair <= 0:
            break
        pair = min(pair, prev)  # initial monotone sequence
        tau += 2.0 * pair
        prev = pair
    return float(min(max(tau, 1.0), n))


def lag1_autocorrelation(r: np.ndarray) -> float:
    r = np.asarray(r, float)
    d = float(r @ r)
    return float(r[1:] @ r[:-1] / d) if d > 0 and r.size > 1 else 0.0


def effective_sample_size(problem: FitProblem, r: np.ndarray) -> dict:
    """Per-curve tau and n_eff and the pooled inflation factor (module docstring, steps 1-2)."""
    per, num, den = {}, 0.0, 0.0
    for i in problem.active:
        sel = problem.owner == i
        ri = r[sel]
        tau_i = integrated_autocorrelation_time(ri)
        wsum = float(np.sum(problem.w[sel] ** 2))
        per[i] = {"n": int(ri.size), "tau": tau_i, "n_eff": ri.size / tau_i,
                  "rho1": lag1_autocorrelation(ri)}
        num += wsum * tau_i
        den += wsum
    tau = num / den if den > 0 else 1.0
    return {"per_curve": per, "tau": float(tau), "n": problem.n, "n_eff": problem.n / tau}


def covariance(problem: FitProblem, J: np.ndarray, cost: float, tau: float) -> dict:
    """Covariance of x, standard errors and correlation (module docstring, step 3)."""
    n, p = J.shape
    s2 = cost / max(n - p, 1)
    out = {"s2": s2, "scale": tau * s2, "cov_x": None, "se_x": np.full(p, np.nan),
           "correlation": None, "condition": math.inf}
    if p == 0:
        return out
    JTJ = J.T @ J
    try:
        u, sv, vt = np.linalg.svd(J, full_matrices=False)
    except np.linalg.LinAlgError:
        return out
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    out["condition"] = cond
    if not np.isfinite(cond) or cond > 1e12:
        return out
    cov = tau * s2 * np.linalg.inv(JTJ)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.outer(se, se)
    np.fill_diagonal(corr, 1.0)
    out.update(cov_x=cov, se_x=se, correlation=np.clip(corr, -1.0, 1.0))
    return out


def t_quantile(n_eff: float, p: int) -> float:
    dof = max(n_eff - p, 1.0)
    return float(_stats.t.ppf(0.975, dof))


class ProfileResult(dict):
    """Interval (x space) and flags of one parameter's profile."""


def profile(problem: FitProblem, x_hat: np.ndarray, cost_min: float, j: int, se_x: float,
            scale: float, q: float, *, cov_x: np.ndarray | None = None, tol: float = 0.05,
            max_refits: int = 5, progress=None) -> ProfileResult:
    """Profile-likelihood interval of free parameter ``j`` (module docstring, step 4).

    Each side starts at the Wald estimate x_hat +- q se and moves by secant steps on the
    signed root z (nearly linear in x when the model is nearly linear) until |z| is within
    ``tol`` of q (about 2.5 % of the half-width), re-fitting the other parameters. Their
    start at a new point is the last solution on the path shifted along the conditional
    direction of the covariance (x_o += C_oj / C_jj dt, exact for a quadratic cost), so a
    re-fit needs one or two iterations. Returns lower/upper (x), the path, and flags.
    """
    name = problem.free[j]
    others = [n for k, n in enumerate(problem.free) if k != j]
    lo_b, hi_b = problem.lower[j], problem.upper[j]
    span = hi_b - lo_b
    x_o_hat = np.delete(x_hat, j)
    if cov_x is not None and np.isfinite(cov_x[j, j]) and cov_x[j, j] > 0:
        direction = np.delete(cov_x[:, j], j) / cov_x[j, j]
    else:
        direction = np.zeros(x_o_hat.size)
    sub = problem.subproblem(others, fixed=problem.values_of(x_hat))
    # cost precision needed: ~1 % of the interval's threshold on the cost scale
    solve_tol = float(min(1e-4, max(1e-9, 0.01 * scale / max(cost_min, 1e-300))))
    points = [(float(x_hat[j]), 0.0)]
    better = None

    def zval(t, ref_t, ref_x):
        nonlocal better
        sub.values0[name] = problem.free_specs[j].from_x(t)
        warm = np.clip(ref_x + direction * (t - ref_t), sub.lower, sub.upper) if others else ref_x
        if others:
            sol = sub.solve(warm, max_nfev=12, tol=solve_tol)
            cost, xw = sol.cost, sol.x
        else:
            cost, xw = sub.cost_of(sub.fun(np.array([]))), warm
        d = cost - cost_min
        if d < -1e-9 * max(cost_min, 1e-300) and (better is None or cost < better[0]):
            better = (cost, t, xw)
        z = math.copysign(math.sqrt(max(d, 0.0) / scale), t - x_hat[j]) if scale > 0 else math.inf
        return z, xw

    result = ProfileResult(name=name, lower=None, upper=None, lower_open=False, upper_open=False,
                           refits=0, points=points)
    for side in (-1.0, 1.0):
        step = q * se_x if np.isfinite(se_x) and se_x > 0 else 0.05 * span
        step = min(max(step, 1e-4 * max(span, 1.0)), span)
        t_prev, z_prev = float(x_hat[j]), 0.0
        ref_t, ref_x = float(x_hat[j]), x_o_hat.copy()
        t = float(np.clip(x_hat[j] + side * step, lo_b, hi_b))
        target = side * q
        found = None
        for _ in range(max_refits):
            if abs(t - t_prev) <= 1e-12:
                break
            z, x_new = zval(t, ref_t, ref_x)
            result["refits"] += 1
            if progress is not None:
                progress()
            points.append((t, z))
            if abs(z - target) <= tol * q:
                found = t
                break
            at_edge = (t <= lo_b + 1e-12) if side < 0 else (t >= hi_b - 1e-12)
            if abs(z) < q and at_edge:
                break
            if (z - target) * (z_prev - target) < 0:      # bracketed: interpolate
                t_new = t_prev + (target - z_prev) * (t - t_prev) / (z - z_prev)
            else:
                slope = (z - z_prev) / (t - t_prev)
                if slope * side <= 0 or not np.isfinite(slope):
                    t_new = x_hat[j] + 2.0 * (t - x_hat[j])  # flat or turning: step further out
                else:
                    t_new = t + (target - z) / slope
                # at most 3x further from the optimum per refit, and not back past the optimum
                far = x_hat[j] + 3.0 * (t - x_hat[j])
                t_new = min(t_new, far) if side > 0 else max(t_new, far)
            t_new = float(np.clip(t_new, lo_b, hi_b))
            ref_t, ref_x = t, x_new
            t_prev, z_prev, t = t, z, t_new
        if found is None:
            # Best available: interpolate the bracket of visited points, else the bound.
            pts = sorted(((tt, zz) for tt, zz in points if (tt - x_hat[j]) * side >= 0),
                         key=lambda a: abs(a[0] - x_hat[j]))
            for (t1, z1), (t2, z2) in zip(pts, pts[1:]):
                if (z1 - target) * (z2 - target) <= 0 and z2 != z1:
                    found = t1 + (target - z1) * (t2 - t1) / (z2 - z1)
                    break
        if found is None:
            found = lo_b if side < 0 else hi_b
            result["lower_open" if side < 0 else "upper_open"] = True
        result["lower" if side < 0 else "upper"] = float(found)
    result["better"] = better
    return result


def at_bound(problem: FitProblem, x: np.ndarray) -> list[bool]:
    return [bool(x[j] - problem.lower[j] < AT_BOUND_X or problem.upper[j] - x[j] < AT_BOUND_X)
            for j in range(problem.p)]


def wald_interval(x_hat: float, se: float, q: float) -> tuple[float, float]:
    return x_hat - q * se, x_hat + q * se


def summarise_values(problem: FitProblem, x: np.ndarray, se_x: Sequence[float]) -> dict[str, float]:
    """Standard errors in the parameters' own units (delta method: value * se_x for log)."""
    out = {}
    for j, s in enumerate(problem.free_specs):
        v = s.from_x(x[j])
        se = float(se_x[j])
        out[s.name] = abs(v) * se if s.log else se
    return out
