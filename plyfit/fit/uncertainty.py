"""Uncertainty of a fit when the residuals are autocorrelated.

Residuals of one curve on its fit grid are strongly autocorrelated (correlated noise,
specimen-to-specimen variation, model error): 160 bins are not 160 independent
observations. plyfit's method, named ``"uncertainty_method"`` in fit.json:

``jacobian-sandwich+iact``
    1. For each curve c, the integrated autocorrelation time of its residuals on the grid,
       tau_c = 1 + 2 sum_k rho_k, with rho_k the lag-k autocorrelation about zero (the model
       is the reference, so a curve offset by specimen scatter counts as correlated) and
       the sum truncated by Geyer's initial positive (monotone) sequence; 1 <= tau_c <= n_c.
       ``n_eff,c = n_c / tau_c``; the fit's n_eff is their sum.
    2. Covariance of x (log parameters), a sandwich over curves:
       (J^T J)^-1 [sum_c (tau_c s_c^2 J_c^T J_c + sigma^2 (1 - phi_c) g_c g_c^T)] (J^T J)^-1,
       with J the Jacobian of the weighted residuals at the optimum (central differences), J_c
       its rows of curve c and s_c^2 that curve's mean squared residual (times n/(n-p)). Each
       curve's information is deflated by its own autocorrelation time and misfit, so fast
       curves with long correlated residuals (which carry most of the information on a and m)
       are not trusted as if their bins were independent.
       The second term puts back what the residuals cannot show: a specimen's deviation is
       mostly a scale of its whole curve (its own level, h(x), G), and where one curve alone
       determines a parameter -- a single specimen at a rate of its own, above all at an
       extreme rate -- the parameters follow that scale and its residuals keep little of it.
       Modelling the deviation as e f_c (f_c the curve's weighted model, e a random relative
       level), its residual is e (I - H_cc) f_c (H = J (J^T J)^-1 J^T, H_cc the block of curve
       c), which keeps the share phi_c = ||(I - H_cc) f_c||^2 / ||f_c||^2, while its score is
       e g_c, g_c = J_c^T f_c. The specimens' level variance sigma^2 is pooled over all
       curves, sum_c eps_c^2 / sum_c (1 - h_c)^2 with eps_c = f_c^T r_c / ||f_c||^2 (the curve's
       level relative to the fit) and h_c = f_c^T H_cc f_c / ||f_c||^2 (what the fit follows of
       it) -- so the scatter seen between replicates is applied to the curve whose own scatter
       the fit hides; it is 0 when sum_c (1 - h_c)^2 < 1 (one curve alone shows no specimen
       scatter: its interval stays the textbook one). (This replaces nothing: the first term
       holds what the residuals do show. Measured choice, below.) Standard errors are reported
       in the parameters' units (delta method: value * se_x for log parameters).
    3. Per parameter, kappa_j = var_sandwich / var_naive (naive = s^2 (J^T J)^-1, s^2 =
       S / (n - p), S the weighted residual sum of squares) is its variance inflation and
       ``n / kappa_j`` its effective sample size.
    4. Profile-likelihood 95 % intervals: for each free parameter the others are re-fitted on
       a path of fixed values; the interval is where the signed root
       z = sign(x - x_hat) sqrt((S_prof - S_min) / (kappa_j s^2)) stays within +-q, with
       q the 97.5 % Student-t quantile at n_eff - p degrees of freedom -- the same scale as
       the standard error, so for a linear model both give the same interval.

Measured (``benchmarks/bench_fit.py --coverage-blind 30``, results in benchmarks/results/): series
from an independent generator (its own solve_ivp model, 2 % specimen scatter of G and of the
stress level, AR(1) + white force noise; one h(x) per series, given to the fit), 30 seeds per
design, Wald intervals. With a single specimen at 500 mm/min next to 5, 25, 125 mm/min x 3
the sandwich without the level term held G in 20/30 (its estimates scattered 1.8x its
standard error) and m in 26/30; with it 27/30 and 29/30 (intervals 1.46x and 1.57x as
wide; k_min, a 1.03-1.05x). On the sample's plan (5, 25, 125 x 3; 40, 60 x 1) and with
replicates at every rate, where the intervals already held the truth in 28-30/30, the term
widens them by 1.0-1.2x. Dividing each curve's tau_c s_c^2 by phi_c instead (a CR2/HC2-type
correction of the long-run variance) also covered, but widened every design by 1.2-1.3x and
G at 500 mm/min by 2.3x, and a one-curve fit of white noise by 7x (its textbook standard
error); cluster-robust CR1-CR3 sandwiches under-covered G (50-83 %). Earlier check with
plyfit's own model (white plus AR(1) noise, rho = 0.98 per sample): 90-95 % per parameter
(``bench_fit.py --coverage``).

Flags: ``at_bound`` when the optimum lies within 1e-3 (in x) of a bound. ``ci95_open``
(lower, upper) when the profile reaches the parameter's bound before z reaches q: the
interval is cut at the bound and the true limit lies beyond it. ``identifiable`` False
when the profile is flat -- it reaches a bound with |z| < q/2, i.e. the data hardly
distinguish the value from the bound's -- or, without profiles, when the standard error of
x exceeds 1 (a factor e in the value) or the Jacobian is singular.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats as _stats

from .problem import FitProblem

UNCERTAINTY_METHOD = (
    "jacobian-sandwich+iact: covariance (J^T J)^-1 [sum over curves of (tau_c s_c^2 J_c^T J_c + "
    "sigma^2 (1 - phi_c) g_c g_c^T)] (J^T J)^-1, "
    "tau_c the integrated autocorrelation time of curve c's residuals on its fit grid (1 + 2 sum of "
    "autocorrelations, Geyer initial-positive-sequence truncation), n_eff = sum of n_c / tau_c; "
    "the second term the share of a specimen-level scale deviation that the parameters follow "
    "(phi_c = ||(I - H_cc) f_c||^2 / ||f_c||^2 kept in the residuals, H the hat matrix, f_c the "
    "curve's weighted model, g_c = J_c^T f_c, sigma^2 the specimens' relative level variance pooled "
    "over curves with leverage correction); "
    "profile-likelihood 95 % intervals on the same scale (threshold q^2 kappa_j s^2 with kappa_j the "
    "parameter's variance inflation, q the Student-t 97.5 % quantile at n_eff - p dof)")

AT_BOUND_X = 1e-3
LEVEL_MIN_DOF = 1.0    # sum of (1 - h_c)^2 needed to estimate the specimens' level variance


def autocorrelation(r: np.ndarray) -> np.ndarray:
    """rho_k, k = 0..n-1, about zero (biased estimator: sum_t r_t r_{t+k} / sum_t r_t^2)."""
    r = np.asarray(r, float)
    n = r.size
    denom = float(r @ r)
    if n == 0 or denom <= 0:
        return np.zeros(max(n, 1))
    f = np.fft.rfft(r, 2 * n)
    return np.fft.irfft(f * np.conj(f), 2 * n)[:n] / denom


def _ips(rho: np.ndarray) -> tuple[float, int]:
    """Geyer's initial positive (monotone) sequence: tau and the number of lags used."""
    n = rho.size
    tau, prev, lags = -1.0, np.inf, 0
    for m in range((n + 1) // 2):
        pair = rho[2 * m] + rho[2 * m + 1] if 2 * m + 1 < n else rho[2 * m]
        if pair <= 0:
            break
        pair = min(pair, prev)
        tau += 2.0 * pair
        prev = pair
        lags = min(2 * m + 2, n)
    return float(min(max(tau, 1.0), n)), lags


def integrated_autocorrelation_time(r: np.ndarray) -> float:
    """tau = 1 + 2 sum_{k>=1} rho_k (about zero), Geyer's initial positive sequence; in [1, n]."""
    r = np.asarray(r, float)
    if r.size < 3 or float(r @ r) <= 0:
        return 1.0
    return _ips(autocorrelation(r))[0]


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
    n_eff = float(sum(v["n_eff"] for v in per.values()))
    return {"per_curve": per, "tau": problem.n / n_eff if n_eff > 0 else 1.0, "n": problem.n,
            "n_eff": n_eff, "tau_weighted": float(num / den) if den > 0 else 1.0}


def level_terms(problem: FitProblem, J: np.ndarray, r: np.ndarray, bread: np.ndarray) -> dict:
    """What the fit absorbs of a random scale deviation of each curve (module docstring, step 2).

    A specimen's deviation modelled as e f_c (f_c the curve's weighted model on its grid,
    f_c = w * measured - r) leaves the residual e (I - H_cc) f_c, H = J (J^T J)^-1 J^T the hat
    matrix of the weighted Jacobian, H_cc its block of curve c (linearised; the spill-over into
    the other curves is left out). Per curve:

    * ``seen_fraction`` phi_c = ||(I - H_cc) f_c||^2 / ||f_c||^2 (1: nothing absorbed, 0: all);
    * ``level_leverage`` h_c = f_c^T H_cc f_c / ||f_c||^2;
    * ``level_deviation`` eps_c = f_c^T r_c / ||f_c||^2 (the curve's level relative to the fit;
      E eps_c^2 ~ (1 - h_c)^2 sigma^2);
    * ``score_direction`` g_c = J_c^T f_c (the score a scale deviation e of curve c adds: e g_c).

    And the pooled relative level variance of the specimens, sigma^2 = sum_c eps_c^2 /
    sum_c (1 - h_c)^2, or 0 when sum_c (1 - h_c)^2 < ``LEVEL_MIN_DOF`` (the curves' levels are
    followed so closely that the data cannot show a specimen scatter -- one curve alone).
    """
    f = problem.w * problem.measured - r
    per, num, den = {}, 0.0, 0.0
    for i in problem.active:
        sel = problem.owner == i
        Jc, fc, rc = J[sel], f[sel], r[sel]
        ff = float(fc @ fc)
        if ff <= 0:
            per[i] = {"seen_fraction": 1.0, "level_leverage": 0.0, "level_deviation": 0.0,
                      "score_direction": np.zeros(J.shape[1])}
            continue
        Hf = Jc @ (bread @ (Jc.T @ fc))
        kept = fc - Hf
        h = float(min(max(float(fc @ Hf) / ff, 0.0), 1.0))
        eps = float(fc @ rc) / ff
        per[i] = {"seen_fraction": float(min(max(float(kept @ kept) / ff, 0.0), 1.0)), "level_leverage": h,
                  "level_deviation": eps, "score_direction": Jc.T @ fc}
        num += eps * eps
        den += (1.0 - h) ** 2
    sigma2 = num / den if den >= LEVEL_MIN_DOF else 0.0
    return {"per_curve": per, "level_variance": sigma2, "level_dof": den}


def covariance(problem: FitProblem, J: np.ndarray, r: np.ndarray, cost: float, ess: dict) -> dict:
    """Covariance of x, standard errors and correlation (module docstring, steps 2-3).

    Sandwich ``(J^T J)^-1 [sum_c (tau_c s_c^2 J_c^T J_c + sigma^2 (1 - phi_c) g_c g_c^T)] (J^T J)^-1``
    over curves c (:func:`level_terms`; stored in ``ess["per_curve"][c]`` as ``seen_fraction``
    and ``level_deviation``, sigma^2 as ``ess["level_variance"]``); also the per-parameter
    scale ``kappa_j s^2`` that the profiles use (``scale_x``).
    """
    n, p = J.shape
    s2 = cost / max(n - p, 1)
    out = {"s2": s2, "scale_x": np.full(p, ess["tau_weighted"] * s2), "cov_x": None,
           "se_x": np.full(p, np.nan), "correlation": None, "condition": math.inf,
           "n_eff_x": np.full(p, ess["n_eff"])}
    if p == 0:
        return out
    try:
        sv = np.linalg.svd(J, compute_uv=False)
    except np.linalg.LinAlgError:
        return out
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    out["condition"] = cond
    if not np.isfinite(cond) or cond > 1e12:
        return out
    bread = np.linalg.inv(J.T @ J)
    lev = level_terms(problem, J, r, bread)
    sigma2 = lev["level_variance"]
    ess["level_variance"], ess["level_dof"] = sigma2, lev["level_dof"]
    meat = np.zeros((p, p))
    dof_fac = n / max(n - p, 1)
    for i, pc in ess["per_curve"].items():
        sel = problem.owner == i
        Jc, rc = J[sel], r[sel]
        s2c = float(rc @ rc) / max(rc.size, 1) * dof_fac
        meat += pc["tau"] * s2c * (Jc.T @ Jc)
        lt = lev["per_curve"].get(i)
        if lt is not None:
            pc["seen_fraction"], pc["level_deviation"] = lt["seen_fraction"], lt["level_deviation"]
            g = lt["score_direction"]
            meat += sigma2 * (1.0 - lt["seen_fraction"]) * np.outer(g, g)
    cov = bread @ meat @ bread
    cov = 0.5 * (cov + cov.T)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    naive = s2 * np.diag(bread)
    kappa = np.where(naive > 0, np.diag(cov) / np.where(naive > 0, naive, 1.0), ess["tau"])
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    np.fill_diagonal(corr, 1.0)
    out.update(cov_x=cov, se_x=se, correlation=np.clip(np.nan_to_num(corr), -1.0, 1.0),
               scale_x=kappa * s2, n_eff_x=n / np.maximum(kappa, 1e-12))
    return out


def t_quantile(n_eff: float, p: int) -> float:
    dof = max(n_eff - p, 1.0)
    return float(_stats.t.ppf(0.975, dof))


class ProfileResult(dict):
    """Interval (x space) and flags of one parameter's profile."""


def profiles(problem: FitProblem, x_hat: np.ndarray, cost_min: float, js: Sequence[int],
             se_x: Sequence[float], scales: Sequence[float], q: float, *,
             cov_x: np.ndarray | None = None, tol: float = 0.05, max_refits: int = 5,
             progress=None) -> dict[str, ProfileResult]:
    """Profile-likelihood intervals of the free parameters ``js`` (module docstring, step 4).

    Each side of each parameter starts at the Wald estimate x_hat +- q se and moves by
    secant steps on the signed root z (nearly linear in x when the model is nearly linear)
    until |z| is within ``tol`` of q (about 2.5 % of the half-width), re-fitting the other
    parameters. Their start at a new point is the last solution on the path shifted along
    the conditional direction of the covariance (x_o += C_oj / C_jj dt, exact for a
    quadratic cost). All sides advance together: their re-fits run in lockstep
    (:func:`plyfit.fit.problem.solve_many`), so one stacked model call serves all of them.
    Returns {name: ProfileResult} with lower/upper (x), the path, refits and the flags
    ``lower_open``/``upper_open`` (the bound was reached before z reached q).
    ``progress(rounds_done, max_refits, n_parameters_done)`` is called after every round
    of re-fits (all open sides together; at most ``max_refits`` rounds).
    """
    from .problem import solve_many

    solve_tol = float(min(1e-4, max(1e-9, 0.01 * float(np.min(scales)) / max(cost_min, 1e-300))))
    results: dict[str, ProfileResult] = {}
    sides = []
    for j in js:
        name = problem.free[j]
        others = [n for k, n in enumerate(problem.free) if k != j]
        lo_b, hi_b = problem.lower[j], problem.upper[j]
        span = hi_b - lo_b
        if cov_x is not None and np.isfinite(cov_x[j, j]) and cov_x[j, j] > 0:
            direction = np.delete(cov_x[:, j], j) / cov_x[j, j]
        else:
            direction = np.zeros(len(others))
        res = ProfileResult(name=name, lower=None, upper=None, lower_open=False, upper_open=False,
                            refits=0, points=[(float(x_hat[j]), 0.0)], better=None,
                            edge_z_lower=None, edge_z_upper=None)
        results[name] = res
        se = float(se_x[j])
        step = q * se if np.isfinite(se) and se > 0 else 0.05 * span
        step = min(max(step, 1e-4 * max(span, 1.0)), span)
        for side in (-1.0, 1.0):
            sides.append({
                "j": j, "name": name, "side": side, "res": res, "dir": direction,
                "sub": problem.subproblem(others, fixed=problem.values_of(x_hat)),
                "lo": lo_b, "hi": hi_b, "scale": float(scales[j]),
                "t_prev": float(x_hat[j]), "z_prev": 0.0, "ref_t": float(x_hat[j]),
                "ref_x": np.delete(x_hat, j), "t": float(np.clip(x_hat[j] + side * step, lo_b, hi_b)),
                "target": side * q, "found": None, "done": False, "n": 0})
    for round_ in range(max_refits):
        for sd in sides:  # a step that cannot move (clipped at the bound it already reached)
            if not sd["done"] and abs(sd["t"] - sd["t_prev"]) <= 1e-12:
                sd["done"] = True
        todo = [sd for sd in sides if not sd["done"]]
        if not todo:
            break
        subs, warms = [], []
        for sd in todo:
            sub = sd["sub"]
            sub.values0[sd["name"]] = problem.free_specs[sd["j"]].from_x(sd["t"])
            warm = sd["ref_x"] + sd["dir"] * (sd["t"] - sd["ref_t"])
            subs.append(sub)
            warms.append(np.clip(warm, sub.lower, sub.upper) if sub.p else warm)
        sols = solve_many(subs, warms, max_iter=12, tol=solve_tol)
        for sd, sol in zip(todo, sols):
            res, t, side, target = sd["res"], sd["t"], sd["side"], sd["target"]
            d = sol.cost - cost_min
            if d < -1e-9 * max(cost_min, 1e-300) and (res["better"] is None or sol.cost < res["better"][0]):
                res["better"] = (sol.cost, t, sol.x)
            z = math.copysign(math.sqrt(max(d, 0.0) / sd["scale"]), t - x_hat[sd["j"]]) \
                if sd["scale"] > 0 else math.inf
            res["refits"] += 1
            sd["n"] += 1
            res["points"].append((t, z))
            at_edge = (t <= sd["lo"] + 1e-12) if side < 0 else (t >= sd["hi"] - 1e-12)
            if at_edge:
                res["edge_z_lower" if side < 0 else "edge_z_upper"] = abs(z)
            if abs(z) < q and at_edge:        # the bound comes first: the interval is open there
                sd["done"] = True
                continue
            if abs(z - target) <= tol * q:
                sd["found"], sd["done"] = t, True
                continue
            xj = float(x_hat[sd["j"]])
            t_prev, z_prev = sd["t_prev"], sd["z_prev"]
            if (z - target) * (z_prev - target) < 0:          # bracketed: interpolate
                t_new = t_prev + (target - z_prev) * (t - t_prev) / (z - z_prev)
            else:
                slope = (z - z_prev) / (t - t_prev)
                if slope * side <= 0 or not np.isfinite(slope):
                    t_new = xj + 2.0 * (t - xj)              # flat or turning: step further out
                else:
                    t_new = t + (target - z) / slope
                far = xj + 3.0 * (t - xj)                    # at most 3x further per re-fit
                t_new = min(t_new, far) if side > 0 else max(t_new, far)
            sd["ref_t"], sd["ref_x"] = t, sol.x
            sd["t_prev"], sd["z_prev"] = t, z
            sd["t"] = float(np.clip(t_new, sd["lo"], sd["hi"]))
        if progress is not None:
            progress(round_ + 1, max_refits, sum(all(sd["done"] for sd in sides if sd["j"] == j) for j in js))
    for sd in sides:
        res, side, target, xj = sd["res"], sd["side"], sd["target"], float(x_hat[sd["j"]])
        found = sd["found"]
        if found is None:
            # Best available: interpolate the bracket of visited points, else the bound.
            pts = sorted(((tt, zz) for tt, zz in res["points"] if (tt - xj) * side >= 0),
                         key=lambda a_: abs(a_[0] - xj))
            for (t1, z1), (t2, z2) in zip(pts, pts[1:]):
                if (z1 - target) * (z2 - target) <= 0 and z2 != z1:
                    found = t1 + (target - z1) * (t2 - t1) / (z2 - z1)
                    break
        at_edge = res.get("edge_z_lower" if side < 0 else "edge_z_upper")
        if found is None or (at_edge is not None and at_edge < q):
            found = sd["lo"] if side < 0 else sd["hi"]
            res["lower_open" if side < 0 else "upper_open"] = True
        res["lower" if side < 0 else "upper"] = float(found)
    return results


def profile(problem: FitProblem, x_hat: np.ndarray, cost_min: float, j: int, se_x: float,
            scale: float, q: float, **kw) -> ProfileResult:
    """The profile of one free parameter (see :func:`profiles`)."""
    se = np.full(problem.p, np.nan)
    se[j] = se_x
    sc = np.full(problem.p, scale)
    return profiles(problem, x_hat, cost_min, [j], se, sc, q, **kw)[problem.free[j]]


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
